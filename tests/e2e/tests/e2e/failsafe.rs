//! Failsafes with real processes: the vehicle killed, telemetry withheld, frames
//! corrupted, the planner failing, the flight controller rebooted.

use std::time::Duration;

use hestia_e2e::{Flavour, Flown, Run, RunOpts, commands_heard, note, serial};

const VIEW_WAIT: Duration = Duration::from_secs(60);

#[test]
fn vehicle_killed_mid_mission_firmware_stops_commanding_within_3_s() {
    let _one = serial();
    let mut run = Run::start(&RunOpts::new(Flavour::ArduPilot, 30));
    assert!(
        run.wait_view(2, VIEW_WAIT).is_some(),
        "no second view:\n{}",
        run.log("firmware.log")
    );
    run.kill_vehicle();
    // Take the dead vehicle's port and listen to what the firmware still sends.
    let heard = commands_heard(&run.mavlink.clone(), Duration::from_secs(6));
    let last = heard.last().map(|(t, _)| *t).unwrap_or_default();
    note(&format!(
        "commands heard after the kill: {}, last at {:.2} s",
        heard.len(),
        last.as_secs_f64()
    ));
    assert!(
        last < Duration::from_millis(3300),
        "still commanding {last:?} after the kill: {:?}",
        heard.last()
    );
    let log = run.log("firmware.log").to_lowercase();
    assert!(
        log.contains("heartbeat"),
        "the firmware says why it stopped:\n{log}"
    );
    run.keep_if_asked();
}

fn hold_during_dropout(autopilot: Flavour) {
    let _one = serial();
    let mut o = RunOpts::new(autopilot, 4);
    // 12 simulated seconds = 3 s real at the test speedup: beyond the firmware's 1 s
    // position timeout.
    o.vehicle_args = vec![
        "--telemetry-dropout-at-view=2".into(),
        "--telemetry-dropout-s=12".into(),
    ];
    let Flown {
        run, report, log, ..
    } = Run::fly(&o, Duration::from_secs(120));
    assert!(
        report.dropout.is_some(),
        "the dropout happened: {report:#?}"
    );
    let d = report.dropout.as_ref().unwrap();
    // The firmware may finish the move it had started when telemetry stopped (at most
    // one step of `max_step_m` = 3 m); then it holds a fixed point. What the vehicle saw
    // in the dropout's second half: one unchanging setpoint, reached by the end.
    let late_spread = d.late_setpoint_spread_m;
    let end_offset = d.end_offset_m.unwrap();
    note(&format!(
        "{autopilot} dropout: max drift {:.2} m, late drift {:.2} m, late setpoint spread {late_spread:.3} m, end offset {end_offset:.3} m, {} setpoints",
        d.max_drift_m, d.late_drift_m, d.setpoints
    ));
    assert!(
        late_spread < 0.3,
        "setpoints moved while telemetry was stale: {d:#?}"
    );
    assert!(
        end_offset < 0.3,
        "the vehicle was not holding at the firmware's point: {d:#?}"
    );
    assert!(d.max_drift_m < 3.5, "{d:#?}");
    assert!(
        log.to_lowercase().contains("hold"),
        "the firmware logs the hold:\n{log}"
    );
    // And the mission resumed: `fly` checked all views, landed, nothing outside the box.
    run.keep_if_asked();
}

#[test]
fn telemetry_dropout_ardupilot_holds() {
    hold_during_dropout(Flavour::ArduPilot);
}

#[test]
fn telemetry_dropout_px4_holds() {
    hold_during_dropout(Flavour::Px4);
}

#[test]
fn corrupt_frames_are_counted_and_the_mission_flies_on() {
    let _one = serial();
    let mut o = RunOpts::new(Flavour::Px4, 10);
    o.vehicle_args = vec!["--corrupt-every=3".into()];
    let Flown {
        run, report, fw, ..
    } = Run::fly(&o, Duration::from_secs(150));
    let corrupted = report.camera.frames_corrupted;
    note(&format!(
        "corrupted {corrupted} of {} frames; views {}",
        report.camera.frames_sent, report.views_captured
    ));
    assert!(corrupted >= 3, "{report:#?}");
    assert!(
        fw.malformed_camera >= corrupted,
        "the firmware counts every corrupt frame: {fw:#?}"
    );
    assert!(fw.ok, "{fw:#?}");
    run.keep_if_asked();
}

#[test]
fn failing_planner_falls_back_and_logs_it() {
    let _one = serial();
    let mut o = RunOpts::new(Flavour::ArduPilot, 10);
    o.planner = "fail".into();
    let Flown { run, log, fw, .. } = Run::fly(&o, Duration::from_secs(150));
    // Every view after the first fell back, but for a boxed-in turn in place (no plan).
    assert!(
        fw.fallbacks + fw.look_arounds >= 9,
        "every plan fell back: {fw:#?}"
    );
    assert!(
        log.to_lowercase().contains("fall"),
        "the fallback is logged:\n{log}"
    );
    run.keep_if_asked();
}

/// The vehicle reboots its flight controller after view 2 (its clock restarts): the
/// firmware ends the mission with that reason and stops; both flavours.
#[test]
fn flight_controller_reboot_mid_mission_ends_it_with_the_reason() {
    for autopilot in [Flavour::ArduPilot, Flavour::Px4] {
        let _one = serial();
        let mut o = RunOpts::new(autopilot, 10);
        o.vehicle_args = vec!["--reboot-at-view=2".into()];
        let mut run = Run::start(&o);
        let status = run.wait_firmware(Duration::from_secs(90));
        let log = run.log("firmware.log");
        let fw = run
            .firmware_result()
            .unwrap_or_else(|| panic!("no HESTIA_RESULT:\n{log}"));
        assert!(status.is_some_and(|s| !s.success()), "{status:?}\n{log}");
        assert!(!fw.ok && fw.reason.contains("rebooted"), "{fw:#?}");
        // The reboot comes with view 2's frame, which may still be fusing (in slices,
        // between loop turns) when the restarted clock is seen: 1 view counts too.
        assert!((1..=3).contains(&fw.views_taken), "{fw:#?}");
        note(&format!(
            "{autopilot}: {} after {} views",
            fw.reason, fw.views_taken
        ));
        run.keep_if_asked();
    }
}
