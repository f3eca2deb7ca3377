//! A mission through a simulated RealSense D435 (`--camera-profile d435`: 848 x 480,
//! 0.3 to 4 m, stereo noise and holes at depth edges), for both autopilot flavours: every
//! view captured, landed, no setpoint outside the safe box, no crash; the companion fused
//! the camera's own frames (its size, with the holes in them). Ignored while it fails (see
//! the reason): run with `--ignored`.

use std::time::Duration;

use hestia_e2e::{Flavour, Run, RunOpts, note, recording_in, serial};
use hestia_firmware::recorder::Recording;
use hestia_sim::profile::CameraProfile;

fn fly(flavour: Flavour) {
    let _one = serial();
    let mut o = RunOpts::new(flavour, 6);
    o.camera = CameraProfile::D435;
    let flown = Run::fly(&o, Duration::from_secs(200));
    assert!(flown.fw.ok, "{}\n{}", flown.fw.reason, flown.log);
    let r = &flown.report;
    assert!(r.crash.is_none(), "{r:#?}");
    let bytes = std::fs::read(recording_in(&flown.run.dir.path().join("state/recordings")))
        .expect("the recording");
    let rec = Recording::parse(&bytes).expect("the recording parses");
    let k = CameraProfile::D435.intrinsics();
    let (mut pixels, mut holes) = (0usize, 0usize);
    for c in rec.captures() {
        assert_eq!((c.frame.width, c.frame.height), (k.width, k.height));
        pixels += c.frame.depth.len();
        holes += c.frame.depth.iter().filter(|&&z| z == 0.0).count();
    }
    assert!(
        holes > 0 && holes < pixels,
        "{holes} holes in {pixels} pixels"
    );
    note(&format!(
        "{flavour} d435: {} views, face coverage {:.3}, {} setpoints ({} outside the box), {:.1} % of pixels no return",
        r.views_captured,
        r.face_coverage,
        r.setpoints,
        r.setpoint_violations,
        100.0 * holes as f64 / pixels as f64
    ));
}

#[test]
#[ignore = "fails: with a D435 (0.3 to 4 m) no 3 x 3 x 3 m block is ever seen clear, so no route leaves the first view, and the look-arounds point at a sky that returns nothing (docs/measured.md, the stereo camera profiles)"]
fn a_d435_mission_flies_within_the_box_on_ardupilot() {
    fly(Flavour::ArduPilot);
}

#[test]
#[ignore = "fails: with a D435 (0.3 to 4 m) no 3 x 3 x 3 m block is ever seen clear, so no route leaves the first view, and the look-arounds point at a sky that returns nothing (docs/measured.md, the stereo camera profiles)"]
fn a_d435_mission_flies_within_the_box_on_px4() {
    fly(Flavour::Px4);
}
