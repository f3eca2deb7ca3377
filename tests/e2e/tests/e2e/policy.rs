//! The learned planner end to end: a model written by `hestia export` flies a SITL
//! mission in the real onboard program, and a truncated model is refused at start-up,
//! logged, and `frontier` flies instead; a started mission builds its model off the loop.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use hestia_e2e::{Flavour, Flown, Impairment, Run, RunOpts, bin, note, serial};
use hestia_mavlink::ground::{GCS_COMPONENT, GCS_SYSTEM, command_long};
use hestia_mavlink::link::{Endpoint, Link};
use mavlink::dialects::ardupilotmega::{MavCmd, MavMessage, MavResult};

use crate::faults::{SETPOINT_GAP_S, assert_streams_within};

/// Longest silence allowed between setpoints while the model builds (see its use).
const START_SETPOINT_GAP_S: f64 = 0.2;

/// The companion.
const COMPANION: (u8, u8) = (1, 191);

/// The shipped model.
fn shipped_model() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/hestia-default.onnx")
}

fn varint(mut n: u64, out: &mut Vec<u8>) {
    while n >= 0x80 {
        out.push((n as u8) | 0x80);
        n >>= 7;
    }
    out.push(n as u8);
}

/// A length-delimited protobuf field.
fn field(number: u64, body: &[u8], out: &mut Vec<u8>) {
    varint(number << 3 | 2, out);
    varint(body.len() as u64, out);
    out.extend_from_slice(body);
}

/// The shipped model made a large one (62 MiB, under the firmware's 64 MiB limit), still
/// valid: a second `graph` field is appended to the `ModelProto`, which protobuf merges
/// into the first, holding one more initializer, `floats` zeros that no node reads. The
/// loader decodes, checks and hands all of it to tract, as it would a large network's
/// weights.
fn large_model(dir: &Path, floats: u64) -> PathBuf {
    let mut tensor = Vec::new();
    varint(1 << 3, &mut tensor); // dims
    varint(floats, &mut tensor);
    varint(2 << 3, &mut tensor); // data_type: FLOAT
    varint(1, &mut tensor);
    field(8, b"hestia_e2e_padding", &mut tensor); // name
    field(9, &vec![0u8; (floats * 4) as usize], &mut tensor); // raw_data
    let mut graph = Vec::new();
    field(5, &tensor, &mut graph); // initializer
    let mut bytes = std::fs::read(shipped_model()).expect("the shipped model");
    field(7, &graph, &mut bytes); // graph
    let path = dir.join("large.onnx");
    std::fs::write(&path, &bytes).unwrap();
    path
}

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

/// Issue 29: the policy's model was loaded and optimised on the companion's loop as the
/// start command was handled (the shipped model held it 230 ms, a 63 MiB one 622 ms), so
/// the streams waited on it. Built on the planner's thread, the start holds the loop no
/// longer than any input may, the setpoints stream from the start within the bound the
/// fault tests keep, and the policy (built while the vehicle takes off) plans every view.
#[test]
fn a_started_policy_mission_builds_its_model_off_the_loop() {
    let _one = serial();
    let tmp = tempfile::tempdir().unwrap();
    let model = large_model(tmp.path(), 62 << 18);
    let mut o = RunOpts::new(Flavour::Px4, 4);
    o.planner = "policy".into();
    o.model = Some(model);
    o.serve = Some(0);
    o.link = Some((Impairment::default(), Impairment::default()));
    let mut run = Run::start(&o);
    let url = run.connect().expect("serve mode has a ground-station port");
    let mut gs = Link::open(Endpoint::parse(&url).unwrap(), GCS_SYSTEM, GCS_COMPONENT).unwrap();
    // Started from the ground station: the interlock refuses until telemetry is in.
    let asked = Instant::now();
    let mut accepted = None;
    while accepted.is_none() && asked.elapsed() < Duration::from_secs(30) {
        gs.send(&command_long(
            MavCmd::MAV_CMD_MISSION_START,
            [0.0; 7],
            COMPANION,
            0,
        ));
        let sent = Instant::now();
        while accepted.is_none() && sent.elapsed() < Duration::from_secs(1) {
            for r in gs.recv(Duration::from_millis(50)) {
                if let MavMessage::COMMAND_ACK(a) = &r.message
                    && (r.header.system_id as u8, r.header.component_id) == COMPANION
                    && a.command == MavCmd::MAV_CMD_MISSION_START
                    && a.result == MavResult::MAV_RESULT_ACCEPTED
                {
                    accepted = Some(sent.elapsed());
                }
            }
        }
    }
    let answered = accepted
        .unwrap_or_else(|| panic!("MISSION_START not accepted:\n{}", run.log("firmware.log")));
    let flown = Instant::now();
    while run.firmware_results().is_empty() && flown.elapsed() < Duration::from_secs(240) {
        assert!(run.firmware_running(), "{}", run.log("firmware.log"));
        gs.recv(Duration::from_millis(200));
    }
    let log = run.log("firmware.log");
    let fw = run
        .firmware_results()
        .into_iter()
        .next()
        .unwrap_or_else(|| panic!("no HESTIA_RESULT:\n{log}"));
    note(&format!(
        "policy start: answered {:.0} ms after it was sent; the loop was held {:.0} ms at most; longest setpoint interval {:.0} ms",
        answered.as_secs_f64() * 1e3,
        fw.longest_stall_ms,
        fw.longest_setpoint_interval_ms
    ));
    assert!(fw.ok, "{fw:#?}\n{log}");
    assert_eq!(fw.planner, "policy", "{fw:#?}");
    assert_eq!(
        fw.fallbacks, 0,
        "the policy planned every view: {fw:#?}\n{log}"
    );
    // The start's handling included (the report's stall runs from the last report).
    assert!(
        fw.longest_stall_ms <= SETPOINT_GAP_S * 1e3,
        "the loop was held {:.0} ms:\n{log}",
        fw.longest_stall_ms
    );
    // The stream, as the proxy saw it, within what PX4 tolerates at this speedup with
    // a margin (it leaves OFFBOARD after 1 s simulated, 250 ms real here): the model's
    // build keeps one of a CI machine's two cores busy for seconds, and the scheduling
    // of the loop and of the proxy beside it is not the companion's (133 ms in CI; up
    // to 164 ms on a machine loaded 3.5 times over, where one run's 104 ms at the proxy
    // was 70 ms in the companion's own account). The hold this guards against was 230 to 622 ms; what the
    // start's handling itself holds is asserted above at 100 ms.
    assert_streams_within("policy start", &run, START_SETPOINT_GAP_S);
    assert!(
        log.contains("built on its thread"),
        "the model was built on the planner's thread:\n{log}"
    );
    run.keep_if_asked();
}
