//! What real autopilots do, reproduced by the mock's profiles (`hestia-vehicle
//! --profile`), against the real companion.

use std::time::{Duration, Instant};

use hestia_e2e::{Flavour, Flown, Run, RunOpts, VehicleEvent, note, serial};

use crate::service::{ground_station, start_mission};

/// The numbers after `key` on `line`, up to the first that is not one ("(1.0, -2.5)").
fn numbers_after(line: &str, key: &str) -> Option<Vec<f64>> {
    let rest = &line[line.find(key)? + key.len()..];
    let mut out = Vec::new();
    for word in rest
        .split([' ', ',', '(', ')', ':'])
        .filter(|w| !w.is_empty())
    {
        match word.parse::<f64>() {
            Ok(v) => out.push(v),
            Err(_) => break,
        }
    }
    Some(out)
}

/// Each fused view of a firmware log, in order: the pose it was fused at (x, y, z, yaw,
/// pitch; degrees) and the pitch it was flown for (the last "flying to" before it).
fn fused_views(log: &str) -> Vec<([f64; 5], f64)> {
    let mut commanded = f64::NAN;
    let mut out = Vec::new();
    for line in log.lines() {
        if let Some(p) = numbers_after(line, " pitch ").filter(|_| line.contains(": flying to (")) {
            commanded = p.first().copied().unwrap_or(f64::NAN);
        }
        if let (Some(at), Some(yaw), Some(pitch)) = (
            numbers_after(line, " fused at "),
            numbers_after(line, ") yaw "),
            numbers_after(line, " pitch "),
        ) && at.len() == 3
        {
            out.push(([at[0], at[1], at[2], yaw[0], pitch[0]], commanded));
        }
    }
    out
}

/// The true camera poses of the captures the vehicle scored, in order (x, y, z, yaw,
/// pitch; degrees).
fn true_captures(seen: &[VehicleEvent]) -> Vec<[f64; 5]> {
    seen.iter()
        .filter_map(|e| match e {
            VehicleEvent::Capture { pose, .. } => Some([
                pose[0],
                pose[1],
                pose[2],
                pose[3].to_degrees(),
                pose[4].to_degrees(),
            ]),
            _ => None,
        })
        .collect()
}

/// Every capture settled, and taken with the camera truly at the pitch it was flown for
/// (within 3 degrees: the settle tolerance and a slew step), some of them well off level.
fn assert_captures_at_commanded_pitch(f: &Flown) {
    let views = fused_views(&f.log);
    let truth = true_captures(&f.run.seen);
    assert_eq!(f.fw.unsettled_captures, 0, "{}", f.log);
    assert_eq!(views.len(), truth.len(), "{views:?}\n{truth:?}");
    let errors: Vec<f64> = views
        .iter()
        .zip(&truth)
        .map(|((_, commanded), t)| (t[4] - commanded).abs())
        .collect();
    note(&format!(
        "capture pitch: commanded {:?}, true {:?}",
        views.iter().map(|v| v.1).collect::<Vec<_>>(),
        truth
            .iter()
            .map(|t| (t[4] * 10.0).round() / 10.0)
            .collect::<Vec<_>>()
    ));
    assert!(errors.iter().all(|e| *e <= 3.0), "{errors:?}");
    assert!(
        views.iter().any(|v| v.1.abs() > 5.0),
        "no view pitched: {views:?}"
    );
}

/// ArduCopter 4.0 with stock parameters on a companion port streams nothing but its
/// heartbeat until asked: the companion asks as soon as it hears it (it used to ask only
/// once it had a position, and waited for ever: "no LOCAL_POSITION_NED within 30 s"), and
/// asks only for what does not come (the gimbal device streams its own status, so the
/// interval 4.0 cannot serve is never asked for, and no command fails).
#[test]
fn a_stock_ardupilot_4_0_streams_nothing_until_asked_and_the_mission_completes() {
    let _one = serial();
    let mut o = RunOpts::new(Flavour::ArduPilot, 4);
    o.vehicle_args = vec!["--profile=ardupilot-4.0-stock".into()];
    let Flown {
        run,
        report,
        log,
        fw,
    } = Run::fly(&o, Duration::from_secs(120));
    note(&format!(
        "stock ArduPilot 4.0: {} after {} views, commands failed {}",
        fw.reason, fw.views_taken, fw.commands_failed
    ));
    assert!(fw.ok, "{}\n{log}", fw.reason);
    assert_eq!(fw.views_taken, 4);
    assert_eq!(fw.commands_failed, 0, "{log}");
    assert!(report.landed, "{report:#?}");
    run.keep_if_asked();
}

/// ArduCopter 4.0 has no gimbal manager: GIMBAL_MANAGER_SET_PITCHYAW is not in its message
/// set, and its mount moves on `MAV_CMD_DO_MOUNT_CONTROL` alone. The companion finds no
/// manager answering and points with that command: every capture at the commanded pitch
/// (it used to send the manager's message only: the camera stayed level, every view
/// "not settled within 20 s").
#[test]
fn without_a_gimbal_manager_the_camera_is_pointed_with_mount_control() {
    let f = fly_pointed(
        Flavour::ArduPilot,
        "ardupilot-4.0-stock",
        "pointed with DO_MOUNT_CONTROL",
    );
    assert_eq!(f.fw.commands_failed, 0, "{}", f.log);
    f.run.keep_if_asked();
}

/// Three views on the mock's `profile`: the mission ends well, the log says `chosen`
/// (the protocol found out), and every capture is at the commanded pitch.
fn fly_pointed(autopilot: Flavour, profile: &str, chosen: &str) -> Flown {
    let _one = serial();
    let mut o = RunOpts::new(autopilot, 3);
    o.vehicle_args = vec![format!("--profile={profile}")];
    let f = Run::fly(&o, Duration::from_secs(150));
    assert!(f.fw.ok, "{}\n{}", f.fw.reason, f.log);
    assert!(f.log.contains(chosen), "{}", f.log);
    assert_captures_at_commanded_pitch(&f);
    f
}

/// PX4 1.15's gimbal manager ignores GIMBAL_MANAGER_SET_PITCHYAW and denies
/// `DO_GIMBAL_MANAGER_PITCHYAW` from a station not in primary control: the companion
/// claims control with `DO_GIMBAL_MANAGER_CONFIGURE` first, and every capture is at the
/// commanded pitch (it used to send the message only: captured level, unsettled).
#[test]
fn a_gimbal_manager_needing_control_is_claimed_and_every_capture_is_at_the_commanded_pitch() {
    let f = fly_pointed(Flavour::Px4, "px4-1.15", "gimbal control claimed");
    assert!(!f.log.contains("denied, not in control"), "{}", f.log);
    f.run.keep_if_asked();
}

/// ArduCopter 4.0 resets home where it arms and reports LOCAL_POSITION_NED from home, but
/// flies position targets from the EKF origin (here, as on a vehicle, where it booted).
/// Three missions of one boot, each landing where its last view was (`finish = "land"`),
/// so each later one arms somewhere else: the companion takes positions in the origin's
/// frame (HOME_POSITION against GPS_GLOBAL_ORIGIN), and the third mission's fused poses
/// are as close to the vehicle's true ones as the first's, every view settled. (It used
/// to take home's positions for the origin's: off by the distance flown from the boot
/// point on every later mission.)
#[test]
fn three_missions_in_one_boot_of_a_home_resetting_ardupilot_are_as_exact_as_the_first() {
    let _one = serial();
    let mut o = RunOpts::new(Flavour::ArduPilot, 2);
    o.serve = Some(0);
    // The EKF origin where the vehicle boots, (0, -9) in the scene: 9 m south of it.
    o.vehicle_args = vec![
        "--profile=ardupilot-4.0-stock".into(),
        "--origin-ned=9,0,0".into(),
    ];
    o.firmware_toml = vec![
        "[scene]".into(),
        "origin_ned = [9.0, 0.0, 0.0]".into(),
        "[mission]".into(),
        "finish = \"land\"".into(),
    ];
    let mut run = Run::start(&o);
    let mut gs = ground_station(&run);
    let mut worst = Vec::new();
    for mission in 1..=3 {
        start_mission(&run, &mut gs);
        let flown = Instant::now();
        while run.firmware_results().len() < mission && flown.elapsed() < Duration::from_secs(180) {
            assert!(run.firmware_running(), "{}", run.log("firmware.log"));
            run.wait_event(Duration::from_millis(200), |_| false);
            gs.recv(Duration::from_millis(10));
        }
        let results = run.firmware_results();
        let fw = results
            .get(mission - 1)
            .unwrap_or_else(|| panic!("mission {mission}: no result\n{}", run.log("firmware.log")));
        assert!(
            fw.ok,
            "mission {mission}: {fw:#?}\n{}",
            run.log("firmware.log")
        );
        assert_eq!(fw.unsettled_captures, 0, "mission {mission}: {fw:#?}");
        // Landed and disarmed before the next start (the interlock wants it anyway).
        run.wait_event(Duration::from_secs(5), |e| {
            matches!(e, VehicleEvent::Disarmed { landed: true, .. })
        });
    }
    let log = run.log("firmware.log");
    // The later missions armed away from the boot point: a new home, off the origin
    // (logged when it moves: a mission may land where it armed).
    let moved: Vec<&str> = log
        .lines()
        .filter(|l| l.contains("LOCAL_POSITION_NED is relative to home"))
        .collect();
    note(&format!("home moved: {moved:#?}"));
    assert!(!moved.is_empty(), "{log}");
    let views = fused_views(&log);
    let truth = true_captures(&run.seen);
    assert_eq!(views.len(), truth.len(), "{views:?}\n{truth:?}");
    let per_mission = views.len() / 3;
    for (m, chunk) in views
        .chunks(per_mission)
        .zip(truth.chunks(per_mission))
        .enumerate()
    {
        let err = chunk
            .0
            .iter()
            .zip(chunk.1)
            .map(|((f, _), t)| {
                ((f[0] - t[0]).powi(2) + (f[1] - t[1]).powi(2) + (f[2] - t[2]).powi(2)).sqrt()
            })
            .fold(0.0f64, f64::max);
        worst.push(err);
        note(&format!(
            "mission {}: worst fused position error {err:.3} m",
            m + 1
        ));
    }
    let report = run.vehicle_report();
    assert!(report.crash.is_none(), "{report:#?}");
    assert_eq!(report.setpoint_violations, 0, "{report:#?}");
    assert!(
        worst[2] <= worst[0] + 0.05 && worst[2] < 0.15,
        "worst fused position error per mission: {worst:?}\n{log}"
    );
    run.keep_if_asked();
}

/// The finish, against ArduCopter's stock RTL (it climbs to RTL_ALT, 15 m, above the
/// 12 m safe box's top): the default `home` flies the companion's route back over the
/// takeoff point and lands there, never above the box; `rtl`, still an option, hands the
/// vehicle to that climb (measured here so the docs can say what it does).
#[test]
fn the_default_finish_flies_home_inside_the_box_and_rtl_climbs_out_of_it() {
    let _one = serial();
    const BOX_TOP: f32 = 12.0;
    let fly = |finish: &str| {
        let mut o = RunOpts::new(Flavour::ArduPilot, 3);
        o.vehicle_args = vec!["--profile=ardupilot-4.0-stock".into()];
        o.firmware_toml = vec!["[mission]".into(), format!("finish = \"{finish}\"")];
        Run::fly(&o, Duration::from_secs(150))
    };
    let home = fly("home");
    let highest = home.report.audit.highest_m.unwrap_or(f32::NAN);
    note(&format!(
        "finish home: highest {highest:.2} m, landed {}, {}",
        home.report.landed, home.fw.reason
    ));
    assert!(home.fw.ok, "{}\n{}", home.fw.reason, home.log);
    assert!(home.report.landed, "{:#?}", home.report);
    assert!(
        home.log.contains("returning over the takeoff point"),
        "{}",
        home.log
    );
    assert!(home.log.contains("MAV_CMD_NAV_LAND"), "{}", home.log);
    assert!(highest <= BOX_TOP + 0.1, "flew to {highest:.2} m");
    assert_eq!(home.report.setpoint_violations, 0);
    home.run.keep_if_asked();

    let rtl = fly("rtl");
    let highest = rtl.report.audit.highest_m.unwrap_or(f32::NAN);
    note(&format!(
        "finish rtl: highest {highest:.2} m, landed {}",
        rtl.report.landed
    ));
    assert!(rtl.report.landed, "{:#?}", rtl.report);
    assert!(
        highest > BOX_TOP + 2.0,
        "the autopilot's RTL climbed to {highest:.2} m"
    );
}

/// A camera on a fixed mount, no gimbal feedback (as the issue flew ArduPilot and PX4):
/// with the mount's pitch configured the frames are fused at it; without, the capture is
/// refused and the mission ends saying why, and returns. It used to fuse the frames as if
/// pitched as commanded: a corrupt grid, reported `ok`.
#[test]
fn without_gimbal_feedback_frames_are_fused_at_the_fixed_mount_or_refused() {
    let _one = serial();
    let opts = |toml: Vec<String>| {
        let mut o = RunOpts::new(Flavour::Px4, 3);
        o.vehicle_args = vec!["--fixed-mount-pitch-deg=20".into()];
        o.firmware_toml = toml;
        o
    };
    let fixed = Run::fly(
        &opts(vec!["[camera]".into(), "fixed_pitch_deg = 20.0".into()]),
        Duration::from_secs(150),
    );
    note(&format!(
        "fixed mount configured: {} after {} views",
        fixed.fw.reason, fixed.fw.views_taken
    ));
    assert!(fixed.fw.ok, "{}\n{}", fixed.fw.reason, fixed.log);
    assert_eq!(fixed.fw.views_taken, 3);
    assert!(
        fixed.log.contains("the camera's fixed mount, 20.0 degrees"),
        "{}",
        fixed.log
    );
    fixed.run.keep_if_asked();

    let (
        status,
        Flown {
            log, fw, report, ..
        },
    ) = Run::run_to_end(&opts(Vec::new()), Duration::from_secs(150));
    note(&format!(
        "no fixed mount configured: {} after {} views",
        fw.reason, fw.views_taken
    ));
    assert!(status.is_some_and(|s| !s.success()), "{status:?}\n{log}");
    assert!(
        !fw.ok && fw.reason.contains("not fused at a pitch nobody measured"),
        "{}",
        fw.reason
    );
    assert_eq!(fw.views_taken, 0);
    assert!(report.landed, "returned and landed: {report:#?}");
    assert_eq!(report.setpoint_violations, 0);
}
