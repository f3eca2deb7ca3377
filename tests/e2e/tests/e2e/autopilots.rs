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
