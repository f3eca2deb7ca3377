//! The learned planner end to end: a model written by `hestia export` flies a SITL
//! mission in the real onboard program, and a truncated model is refused at start-up,
//! logged, and `frontier` flies instead.

use std::process::Command;
use std::time::Duration;

use hestia_e2e::{Flavour, Flown, Run, RunOpts, bin, serial};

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

fn fly(model: std::path::PathBuf, views: usize) -> Flown {
    let mut o = RunOpts::new(Flavour::ArduPilot, views);
    o.planner = "policy".into();
    o.model = Some(model);
    Run::fly(&o, Duration::from_secs(150))
}

#[test]
fn exported_policy_flies_the_mission() {
    let _one = serial();
    let tmp = tempfile::tempdir().unwrap();
    let Flown { run, log, fw, .. } = fly(export(tmp.path()), 6);
    assert_eq!(fw.planner, "policy", "{fw:#?}");
    assert_eq!(
        fw.fallbacks, 0,
        "the policy planned every view: {fw:#?}\n{log}"
    );
    assert!(
        log.contains(&format!(
            "{}={}",
            hestia_core::observation::KEY_CONTRACT_VERSION,
            hestia_core::observation::CONTRACT_VERSION
        )),
        "{log}"
    );
    run.keep_if_asked();
}

#[test]
fn truncated_policy_is_refused_and_frontier_flies() {
    let _one = serial();
    let tmp = tempfile::tempdir().unwrap();
    let model = export(tmp.path());
    let bytes = std::fs::read(&model).unwrap();
    std::fs::write(&model, &bytes[..bytes.len() / 3]).unwrap();
    let Flown { run, log, fw, .. } = fly(model, 5);
    assert_eq!(fw.planner, "frontier", "{fw:#?}");
    assert!(fw.fallbacks >= 1, "{fw:#?}");
    assert!(
        log.contains("truncated or corrupt"),
        "the refusal is logged:\n{log}"
    );
    run.keep_if_asked();
}
