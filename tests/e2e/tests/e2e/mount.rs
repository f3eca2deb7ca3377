//! A camera fixed to the body, rolled on it and off the autopilot's point: with its mount
//! in `[camera.mount]` the companion fuses the house where it is; told only its pitch, it
//! fuses a house that is not there.

use std::time::Duration;

use hestia_e2e::{Flavour, Run, RunOpts, note, recording_in, serial};
use hestia_firmware::config::Config;
use hestia_firmware::recorder::{Recording, schema::GRID_CELL};
use hestia_sim::dataset::default_scene;
use hestia_sim::placement::Placement;
use hestia_sim::surface::Surface;

/// The camera on the body: 20 degrees down, rolled 25 degrees, 40 cm ahead, 20 cm right,
/// 10 cm down of the autopilot's point.
const VEHICLE: [&str; 3] = [
    "--fixed-mount-pitch-deg=20",
    "--fixed-mount-roll-deg=25",
    "--camera-offset=0.4,0.2,0.1",
];

/// Occupied voxels above the ground whose centre is farther than this from the house's
/// surface hold nothing: a voxel's half diagonal (0.87 m) and a quarter metre.
const NOTHING_WITHIN_M: f32 = 1.12;

/// The mission's onboard occupied voxels above the ground, and how many of them hold
/// nothing of the house.
fn fly(flavour: Flavour, mount: &[&str]) -> (usize, usize) {
    let mut o = RunOpts::new(flavour, 4);
    o.vehicle_args = VEHICLE.map(String::from).to_vec();
    o.firmware_toml = mount.iter().map(|s| s.to_string()).collect();
    let flown = Run::fly(&o, Duration::from_secs(150));
    assert!(flown.fw.ok, "{}\n{}", flown.fw.reason, flown.log);
    let dir = flown.run.dir.path();
    let cfg = Config::load(&dir.join("firmware.toml")).expect("the run's config");
    let bytes = std::fs::read(recording_in(&dir.join("state/recordings"))).unwrap();
    let rec = Recording::parse(&bytes).expect("the recording");
    let grid = &rec.captures().last().expect("a capture").grid;
    let house = Surface::new(
        &default_scene()
            .load_placed(&Placement::at(0.0, 0.0))
            .expect("the default scene"),
        0.0,
    )
    .expect("the house's surface");
    const G: usize = hestia_core::DEFAULT_G;
    let scene = cfg.scene.bounds;
    let (mut occupied, mut empty) = (0, 0);
    for v in hestia_core::scene::voxels::<G>() {
        let at = ((v[2] * G + v[1]) * G + v[0]) * GRID_CELL;
        // State code 3: occupied (`schema::grid_cells`); the ground's voxels left out.
        if grid[at] != 3 || v[2] == 0 {
            continue;
        }
        occupied += 1;
        let c = scene.voxel_centre::<G>(v);
        if house
            .segment_distance(c, c)
            .is_none_or(|d| d > NOTHING_WITHIN_M)
        {
            empty += 1;
        }
    }
    flown.run.keep_if_asked();
    (occupied, empty)
}

#[test]
fn a_rolled_camera_off_the_centre_is_fused_where_it_is_when_its_mount_is_configured() {
    let _one = serial();
    let told = [
        "[camera.mount]",
        "attitude = \"body\"",
        "pitch_deg = 20.0",
        "roll_deg = 25.0",
        "offset_m = [0.4, 0.2, 0.1]",
    ];
    let (occupied, empty) = fly(Flavour::Px4, &told);
    note(&format!(
        "body mount configured: {empty} of {occupied} occupied voxels hold nothing"
    ));
    let (occupied_blind, empty_blind) = fly(Flavour::Px4, &["[camera]", "fixed_pitch_deg = 20.0"]);
    note(&format!(
        "only its pitch configured: {empty_blind} of {occupied_blind} occupied voxels hold nothing"
    ));
    assert!(occupied > 20, "{occupied}");
    assert!(empty * 20 <= occupied, "{empty} of {occupied}");
    assert!(
        empty_blind * 5 > occupied_blind,
        "the roll unaccounted for should misplace the house: {empty_blind} of {occupied_blind}"
    );
}
