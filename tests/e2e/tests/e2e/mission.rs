//! A full mission through `hestia sitl`, for both autopilot flavours: at least 10 views,
//! landed, coverage above the threshold, no setpoint outside the safe box; recorded, and
//! replayed bit-identically by `hestia replay`. The ArduPilot flavour's recording is also
//! cut at a random byte (replay reports how far it got) and tampered with (replay names
//! the altered view).

use std::path::{Path, PathBuf};
use std::process::Command;

use hestia_e2e::{Report, SPEEDUP, alter_depth, bin, note, recording_in, replay, serial};

const VIEWS: usize = 10;

/// Face coverage a 10-view mission of the default planner (the shipped policy) must reach
/// on the default scene (procedural:house:0). Measured on c3034c4 with `hestia sitl
/// --views 10 --speedup 4 --autopilot px4`: 97.9 to 100 % over 8 runs (ArduPilot 98.5 to
/// 100 % over 4); before the boxed-in look-around, 3 PX4 runs in 8 were trapped in front of
/// the house at 28 to 35 %. The threshold leaves room for timing-dependent differences in
/// where the views are taken (captures are taken where the vehicle settled, not where
/// planned) while still failing a trapped mission, or one that loses the gimbal pitch, the
/// pose timestamps or half its views, which each cost far more.
const MIN_FACE_COVERAGE: f64 = 0.80;

/// The one recording `hestia sitl --record` left in `dir`.
fn recording(dir: &Path) -> PathBuf {
    let file = recording_in(dir);
    assert!(
        file.with_extension("truth.json").is_file(),
        "ground truth kept beside it"
    );
    file
}

fn mission(autopilot: &str) -> (tempfile::TempDir, PathBuf) {
    let _one = serial();
    let dir = tempfile::tempdir().unwrap();
    let t0 = std::time::Instant::now();
    let out = Command::new(bin("hestia"))
        .args(["sitl", "--views", &VIEWS.to_string(), "--timeout", "150"])
        .arg(format!("--autopilot={autopilot}"))
        .arg(format!("--speedup={SPEEDUP}"))
        .arg(format!("--min-coverage={MIN_FACE_COVERAGE}"))
        .arg("--keep")
        .arg(dir.path())
        .arg("--record")
        .arg(dir.path().join("rec"))
        .output()
        .expect("run hestia sitl");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let firmware_log = std::fs::read_to_string(dir.path().join("firmware.log")).unwrap_or_default();
    assert!(
        out.status.success(),
        "hestia sitl failed:\n{stdout}\n{}\nfirmware log tail:\n{}",
        String::from_utf8_lossy(&out.stderr),
        tail(&firmware_log)
    );
    let report = Report::read(&dir.path().join("vehicle-report.json")).unwrap();
    note(&format!(
        "{autopilot}: {} views, face coverage {:.3}, voxel coverage {:.3}, {} setpoints, wall {:.1} s",
        report.views_captured,
        report.face_coverage,
        report.voxel_coverage,
        report.setpoints,
        t0.elapsed().as_secs_f64()
    ));
    assert!(report.views_captured >= 10, "{report:#?}");
    assert!(report.landed, "{report:#?}");
    assert!(report.took_off);
    assert_eq!(report.setpoint_violations, 0, "{report:#?}");
    assert!(report.setpoints > 100, "the firmware streamed setpoints");
    assert_eq!(report.fence_breaches, 0);
    assert!(
        f64::from(report.face_coverage) >= MIN_FACE_COVERAGE,
        "{report:#?}"
    );
    assert!(
        stdout.contains("view 10 of 10"),
        "progress shown:\n{stdout}"
    );
    let rec = recording(&dir.path().join("rec"));
    let size = std::fs::metadata(&rec).unwrap().len();
    let (ok, shown) = replay(&rec, &[]);
    assert!(ok, "replay diverged:\n{shown}");
    // Every view after the first was planned, but for the turns in place of a boxed-in
    // vehicle and the approaches to a configured view that waits, which no planner gave.
    let fw = hestia_e2e::firmware_result(&firmware_log).expect("the firmware's result");
    assert!(fw.look_arounds <= 2, "{fw:#?}");
    assert!(
        shown.contains(&format!(
            "bit-identical: {VIEWS} grids and {} plans",
            VIEWS - 1 - (fw.look_arounds + fw.approaches) as usize
        )),
        "{shown}"
    );
    note(&format!(
        "{autopilot}: recording {:.2} MB, {:.0} kB per view; replayed bit-identically",
        size as f64 / 1e6,
        size as f64 / 1e3 / VIEWS as f64
    ));
    (dir, rec)
}

fn tail(s: &str) -> String {
    let lines: Vec<&str> = s.lines().collect();
    lines[lines.len().saturating_sub(40)..].join("\n")
}

#[test]
fn ardupilot_mission_completes_lands_covers_and_replays() {
    let (dir, rec) = mission("ardupilot");
    cut_recording_replays_as_far_as_it_goes(&rec, dir.path());
    altered_frame_is_named_by_replay(&rec, dir.path());
}

#[test]
fn px4_mission_completes_lands_covers_and_replays() {
    mission("px4");
}

/// Cut at a random byte of the middle half (the seed is printed to rerun a failure).
fn cut_recording_replays_as_far_as_it_goes(rec: &Path, dir: &Path) {
    let bytes = std::fs::read(rec).unwrap();
    let seed = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64;
    let mut rng = hestia_core::rng::SplitMix64::new(seed);
    let cut = bytes.len() / 4 + rng.below(bytes.len() as u64 / 2) as usize;
    let part = dir.join("cut.mcap");
    std::fs::write(&part, &bytes[..cut]).unwrap();
    let (ok, shown) = replay(&part, &[]);
    let context = format!("cut at {cut} of {} (seed {seed}):\n{shown}", bytes.len());
    assert!(ok, "{context}");
    let views: usize = shown
        .split("cut off after view ")
        .nth(1)
        .and_then(|s| s.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no 'cut off after view N': {context}"));
    assert!((1..VIEWS).contains(&views), "{context}");
    assert!(shown.contains("bit-identical"), "{context}");
    note(&format!(
        "cut at {cut} of {} bytes: {views} views replayed",
        bytes.len()
    ));
}

/// A wall 1 m in front of the camera painted into view 3's depth frame.
fn altered_frame_is_named_by_replay(rec: &Path, dir: &Path) {
    let altered = dir.join("altered.mcap");
    alter_depth(rec, &altered, 3, |d| {
        let n = d.len();
        d[n / 3..2 * n / 3].fill(1.0);
    })
    .unwrap();
    let (ok, shown) = replay(&altered, &[]);
    assert!(!ok, "an altered frame replayed clean:\n{shown}");
    assert!(
        shown.contains("DIVERGED: view 3: the fused grid differs"),
        "{shown}"
    );
    // The views before it still replay identically.
    assert!(shown.contains("view 2: grid identical"), "{shown}");
}
