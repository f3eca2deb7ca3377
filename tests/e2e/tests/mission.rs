//! A full mission through `hestia sitl`, for both autopilot flavours: at least 10 views,
//! landed, coverage above the threshold, no setpoint outside the safe box.

use std::process::Command;

use hestia_e2e::{Report, SPEEDUP, bin, note, serial};

/// Face coverage a 10-view frontier mission must reach on the default scene
/// (procedural:house:0). Measured with `hestia sitl --views 10 --speedup 4`: 95.6 %
/// (ArduPilot) and 96.1 % (PX4), 98.3 % voxel coverage for both; coverage saturates by
/// view 6. The threshold leaves 15 points for timing-dependent differences in where the
/// views are taken (captures are taken where the vehicle settled, not where planned) while
/// still failing a mission that loses the gimbal pitch, the pose timestamps or half its
/// views, which each cost far more.
const MIN_FACE_COVERAGE: f64 = 0.80;

fn mission(autopilot: &str) {
    let _one = serial();
    let dir = tempfile::tempdir().unwrap();
    let t0 = std::time::Instant::now();
    let out = Command::new(bin("hestia"))
        .args(["sitl", "--views", "10", "--timeout", "150"])
        .arg(format!("--autopilot={autopilot}"))
        .arg(format!("--speedup={SPEEDUP}"))
        .arg(format!("--min-coverage={MIN_FACE_COVERAGE}"))
        .arg("--keep")
        .arg(dir.path())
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
}

fn tail(s: &str) -> String {
    let lines: Vec<&str> = s.lines().collect();
    lines[lines.len().saturating_sub(40)..].join("\n")
}

#[test]
fn ardupilot_mission_completes_lands_and_covers() {
    mission("ardupilot");
}

#[test]
fn px4_mission_completes_lands_and_covers() {
    mission("px4");
}
