//! The learned planner end to end: a model written by `hestia export` flies a SITL
//! mission in the real onboard program, and a truncated model is refused at start-up,
//! logged, and `frontier` flies instead.

use std::process::Command;
use std::time::Duration;

use hestia_e2e::{Run, RunOpts, bin, serial};

/// Exports a random network of the default widths (same graph and cost as a trained one).
fn export(dir: &std::path::Path) -> std::path::PathBuf {
    let model = dir.join("policy.onnx");
    let out = Command::new(bin("hestia"))
        .args(["export", "--seed", "11", "--out"])
        .arg(&model)
        .output()
        .expect("run hestia export");
    assert!(
        out.status.success(),
        "hestia export failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    model
}

fn fly(model: std::path::PathBuf, views: usize) -> (Run, serde_json::Value, String) {
    let mut o = RunOpts::new("ardupilot", views);
    o.planner = "policy".into();
    o.model = Some(model);
    let mut run = Run::start(&o);
    let status = run.wait_firmware(Duration::from_secs(150));
    let log = run.log("firmware.log");
    assert!(
        status.is_some_and(|s| s.success()),
        "firmware failed:\n{log}"
    );
    let report = run.vehicle_report();
    assert_eq!(report["landed"], true, "{report:#}");
    assert_eq!(report["setpoint_violations"], 0, "{report:#}");
    assert!(
        report["views_captured"].as_u64().unwrap() >= views as u64,
        "{report:#}"
    );
    (run, report, log)
}

#[test]
fn exported_policy_flies_the_mission() {
    let _one = serial();
    let tmp = tempfile::tempdir().unwrap();
    let (run, _, log) = fly(export(tmp.path()), 6);
    let fw = run.firmware_result().expect("firmware result line");
    assert_eq!(fw["planner"], "policy", "{fw:#}");
    assert_eq!(
        fw["fallbacks"], 0,
        "the policy planned every view: {fw:#}\n{log}"
    );
    assert!(log.contains("hestia.contract_version=1"), "{log}");
    run.keep_if_asked();
}

#[test]
fn truncated_policy_is_refused_and_frontier_flies() {
    let _one = serial();
    let tmp = tempfile::tempdir().unwrap();
    let model = export(tmp.path());
    let bytes = std::fs::read(&model).unwrap();
    std::fs::write(&model, &bytes[..bytes.len() / 3]).unwrap();
    let (run, _, log) = fly(model, 5);
    let fw = run.firmware_result().expect("firmware result line");
    assert_eq!(fw["planner"], "frontier", "{fw:#}");
    assert!(fw["fallbacks"].as_u64().unwrap() >= 1, "{fw:#}");
    assert!(
        log.contains("truncated or corrupt"),
        "the refusal is logged:\n{log}"
    );
    run.keep_if_asked();
}
