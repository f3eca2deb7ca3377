//! Never through the object: missions around the default scene (procedural:house:0) with
//! the mock flight controller checking the vehicle's body against the house on every
//! physics step. Each planner, on both autopilot flavours, is given two configured views on
//! opposite sides of the house, low, whose straight line goes through it: the second waits
//! until what the views see opens a route round the house, and is flown by it, without a
//! crash. With the route switched off
//! (`planner.transit = "straight"`, a test switch) the same kind of mission crashes, the
//! mock says where and when, and `hestia sitl` fails.

use std::process::Command;
use std::time::Duration;

use hestia_core::Vec3;
use hestia_e2e::{Flavour, Flown, Run, RunOpts, SPEEDUP, VehicleEvent, bin, note, serial};
use hestia_sim::dataset::default_scene;
use hestia_sim::placement::Placement;
use hestia_sim::surface::Surface;

/// Views per mission: enough for `random`, the slowest to see round the house, to open a
/// route to the far view (8 were not, on both flavours; 12 were).
const VIEWS: usize = 12;

/// The two configured views, on opposite sides of the house, low: the straight line
/// between them goes through it.
const NEAR: [f32; 3] = [0.0, -8.0, 2.0];
const FAR: [f32; 3] = [0.0, 8.0, 2.0];

/// The two configured views' straight line goes through the house (checked, so a test
/// cannot pass by missing it).
fn assert_across_the_house() {
    assert!(
        house().segment_meets(NEAR.into(), FAR.into()),
        "the configured views' straight line misses the house"
    );
}

/// `[[mission.initial_views]]` lines for a view at `p` looking at the house.
fn configured_view(p: [f32; 3]) -> Vec<String> {
    vec![
        "[[mission.initial_views]]".into(),
        format!("position = [{}, {}, {}]", p[0], p[1], p[2]),
        "look_at = [0.0, 0.0, 2.0]".into(),
    ]
}

/// The capture positions of a run, in order (scene ENU).
fn captures(seen: &[VehicleEvent]) -> Vec<Vec3> {
    seen.iter()
        .filter_map(|e| match e {
            VehicleEvent::Capture { pose, .. } => {
                Some(Vec3::new(pose[0] as f32, pose[1] as f32, pose[2] as f32))
            }
            _ => None,
        })
        .collect()
}

/// The house the vehicle flies around, as the vehicle places it.
fn house() -> Surface {
    let mesh = default_scene()
        .load_placed(&Placement::at(0.0, 0.0))
        .expect("the default scene");
    Surface::new(&mesh, 0.0).expect("the house's surface")
}

/// Consecutive views whose straight line goes through the house.
fn straight_crossings(house: &Surface, views: &[Vec3]) -> usize {
    views
        .windows(2)
        .filter(|w| house.segment_meets(w[0], w[1]))
        .count()
}

fn fly(autopilot: Flavour, planner: &str) -> (Flown, usize) {
    let mut o = RunOpts::new(autopilot, VIEWS);
    o.planner = planner.into();
    o.firmware_toml = [configured_view(NEAR), configured_view(FAR)].concat();
    if planner == "policy" {
        o.model = Some(
            std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../../models/hestia-default.onnx"),
        );
    }
    let flown = Run::fly(&o, Duration::from_secs(200));
    let r = &flown.report;
    assert!(
        r.crash.is_none(),
        "{planner} crashed: {:?}\n{}",
        r.crash,
        flown.log
    );
    let views = captures(&flown.run.seen);
    assert!(views.len() >= VIEWS, "{planner}: {} views", views.len());
    // Both configured views captured where they were configured (the capture is where the
    // vehicle settled), the far one by a route round the house.
    for p in [NEAR, FAR].map(Vec3::from) {
        let d = views
            .iter()
            .map(|v| (v - p).norm())
            .fold(f32::INFINITY, f32::min);
        assert!(
            d <= 0.5,
            "{autopilot:?} {planner}: no capture at {p:?} (nearest {d:.2} m):\n{}",
            flown.log
        );
    }
    assert!(
        flown.fw.landed,
        "{planner}: not landed home:\n{}",
        flown.log
    );
    // The way home counts too: the mission ends with a route back over the takeoff
    // point, where the first view was captured (a hover after the takeoff).
    let mut path = views.clone();
    path.push(views[0]);
    let crossings = straight_crossings(&house(), &path);
    note(&format!(
        "{autopilot:?} {planner}: {} views, {:.1} m of routes, {} route replans, {} straight lines between views (and home) through the house, 0 crashes",
        views.len(),
        flown.fw.route_m,
        flown.fw.route_replans,
        crossings
    ));
    (flown, crossings)
}

/// Every planner, both flavours: no crash, every view (the two configured ones across the
/// house included), landed home. How often a straight line between two of its other views
/// (or home) would have gone through the house is noted; that straight transits through
/// this house crash is shown by the test below, with the same two views.
#[test]
fn every_planner_flies_round_the_house_without_a_crash() {
    let _one = serial();
    assert_across_the_house();
    let mut crossings = 0;
    for autopilot in [Flavour::ArduPilot, Flavour::Px4] {
        for planner in ["frontier", "policy", "random", "orbit"] {
            let (flown, c) = fly(autopilot, planner);
            assert!(flown.fw.route_m > 0.0, "{:#?}", flown.fw);
            crossings += c;
            flown.run.keep_if_asked();
        }
    }
    note(&format!(
        "straight lines between views (or home) through the house, all flights: {crossings}"
    ));
}

/// The route switched off: the mock reports the crash and `hestia sitl` fails.
#[test]
fn flying_straight_through_the_house_crashes_and_sitl_fails() {
    let _one = serial();
    assert_across_the_house();
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(bin("hestia"))
        .args([
            "sitl",
            "--views",
            "12",
            "--timeout",
            "150",
            "--planner",
            "orbit",
        ])
        .arg(format!("--speedup={SPEEDUP}"))
        .args(["--firmware-toml", "transit = \"straight\""])
        .args(
            [configured_view(NEAR), configured_view(FAR)]
                .concat()
                .iter()
                .flat_map(|line| ["--firmware-toml", line]),
        )
        .arg("--keep")
        .arg(dir.path())
        .output()
        .expect("run hestia sitl");
    let said = format!(
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(!out.status.success(), "a crash passed:\n{said}");
    assert!(said.contains("crashed into the scene at t = "), "{said}");
    let report = hestia_e2e::Report::read(&dir.path().join("vehicle-report.json")).unwrap();
    let crash = report.crash.expect("the vehicle's report has the crash");
    let at = Vec3::from(crash.position_enu);
    let house = house();
    let (d, _) = house.nearest(at).unwrap();
    assert!(
        d <= crash.body_radius_m + 1e-3,
        "the crash is where the body touched the house: {d} m from it"
    );
    note(&format!("straight transits: {crash}"));
}
