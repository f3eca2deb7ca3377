//! What real autopilots do, reproduced by the mock's profiles (`hestia-vehicle
//! --profile`), against the real companion.

use std::time::Duration;

use hestia_e2e::{Flavour, Flown, Run, RunOpts, note, serial};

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
