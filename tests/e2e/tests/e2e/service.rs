//! The companion as a long-lived service, reached as a ground station reaches it: through
//! the vehicle's routing (`hestia sitl --serve`'s pair). It stays idle until started,
//! flies a started mission and idles again, takes a model over MAVLink FTP and activates
//! it (`hestia flash`), and an upload survives a link that loses a fifth of the datagrams
//! each way.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use hestia_e2e::proxy::LossyProxy;
use hestia_e2e::{Flavour, Run, RunOpts, VehicleEvent, bin, note, serial};
use hestia_firmware::messages;
use hestia_mavlink::ftp::client::{FtpClient, FtpOptions, UploadReport};
use hestia_mavlink::ftp::ftp_crc32;
use hestia_mavlink::ground::{GCS_COMPONENT, GCS_SYSTEM, command_long};
use hestia_mavlink::link::{Endpoint, Link};
use hestia_mavlink::mavparse::Received;
use mavlink::dialects::ardupilotmega::{
    MavCmd, MavMessage, MavModeFlag, MavResult, MavState, MavType,
};
use sha2::{Digest, Sha256};

/// The companion.
const COMPANION: (u8, u8) = (1, 191);
/// The autopilot.
const AUTOPILOT: (u8, u8) = (1, 1);

/// A served pair: the firmware idle, the vehicle's ground-station port on a free port.
fn serve(views: usize) -> Run {
    let mut o = RunOpts::new(Flavour::ArduPilot, views);
    o.serve = Some(0);
    Run::start(&o)
}

/// A ground station's link to the served pair (`--connect`).
pub(crate) fn ground_station(run: &Run) -> Link {
    let url = run.connect().expect("serve mode has a ground-station port");
    Link::open(Endpoint::parse(&url).unwrap(), GCS_SYSTEM, GCS_COMPONENT).unwrap()
}

fn from(r: &Received) -> (u8, u8) {
    (r.header.system_id as u8, r.header.component_id)
}

fn gcs_heartbeat() -> MavMessage {
    let mut m = messages::heartbeat(MavState::MAV_STATE_ACTIVE);
    if let MavMessage::HEARTBEAT(h) = &mut m {
        h.mavtype = MavType::MAV_TYPE_GCS;
    }
    m
}

/// Sends MISSION_START from the ground station `gs` until the companion accepts it (the
/// interlock refuses while the telemetry is not in yet), up to 30 s; the refusals heard
/// and how long it took.
pub(crate) fn start_mission(run: &Run, gs: &mut Link) -> (Vec<String>, Duration) {
    let start = Instant::now();
    let mut refusals = Vec::new();
    let mut accepted = false;
    let mut confirmation = 0u8;
    while !accepted && start.elapsed() < Duration::from_secs(30) {
        let start_cmd = command_long(
            MavCmd::MAV_CMD_MISSION_START,
            [0.0; 7],
            COMPANION,
            confirmation,
        );
        gs.send(&start_cmd);
        confirmation = confirmation.saturating_add(1);
        let sent = Instant::now();
        while sent.elapsed() < Duration::from_secs(1) && !accepted {
            for r in gs.recv(Duration::from_millis(50)) {
                if from(&r) != COMPANION {
                    continue;
                }
                match &r.message {
                    MavMessage::COMMAND_ACK(a) if a.command == MavCmd::MAV_CMD_MISSION_START => {
                        if a.result == MavResult::MAV_RESULT_ACCEPTED {
                            accepted = true;
                        } else {
                            // Refused (the interlock: telemetry not in yet): a new try.
                            refusals.push(format!("{:?}", a.result));
                            confirmation = 0;
                        }
                    }
                    MavMessage::STATUSTEXT(t) => {
                        refusals.push(t.text.to_str().unwrap_or("").to_string());
                    }
                    _ => {}
                }
            }
        }
    }
    assert!(
        accepted,
        "MISSION_START not accepted: {refusals:?}\n{}",
        run.log("firmware.log")
    );
    (refusals, start.elapsed())
}

/// The shipped model.
fn default_model() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/hestia-default.onnx")
}

fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

#[test]
fn the_companion_idles_until_started_flies_and_idles_again() {
    let _one = serial();
    let mut run = serve(2);
    let mut gs = ground_station(&run);

    // (a) Idle: five seconds of heartbeats through the router, both the autopilot's and
    // the companion's, and nothing armed or switched.
    let start = Instant::now();
    let (mut fc_modes, mut companion_beats) = (Vec::new(), 0);
    let mut last_beat = None::<Instant>;
    while start.elapsed() < Duration::from_secs(5) {
        if last_beat.is_none_or(|t| t.elapsed() >= Duration::from_secs(1)) {
            last_beat = Some(Instant::now());
            gs.send(&gcs_heartbeat());
        }
        for r in gs.recv(Duration::from_millis(50)) {
            if let MavMessage::HEARTBEAT(h) = &r.message {
                match from(&r) {
                    AUTOPILOT => fc_modes.push((
                        h.custom_mode,
                        h.base_mode
                            .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED),
                    )),
                    COMPANION => {
                        companion_beats += 1;
                        assert_eq!(h.mavtype, MavType::MAV_TYPE_ONBOARD_CONTROLLER);
                    }
                    _ => {}
                }
            }
        }
    }
    assert!(
        fc_modes.len() >= 3,
        "autopilot heartbeats at the ground station: {fc_modes:?}"
    );
    assert!(
        companion_beats >= 3,
        "companion heartbeats at the ground station: {companion_beats}"
    );
    assert!(
        fc_modes.iter().all(|&m| m == fc_modes[0] && !m.1),
        "the autopilot changed mode or armed while the companion idled: {fc_modes:?}"
    );
    let acted = run.wait_event(Duration::from_millis(200), |e| {
        matches!(e, VehicleEvent::Armed { .. } | VehicleEvent::Status { .. })
    });
    assert_eq!(acted, None, "the idle companion moved the vehicle");
    assert!(run.firmware_results().is_empty());

    // (c) A start from the ground station, through the router, is accepted.
    let (refusals, took) = start_mission(&run, &mut gs);
    note(&format!(
        "MISSION_START accepted after {:.1} s ({refusals:?})",
        took.as_secs_f64()
    ));

    // The two-view mission flies and ends well; the firmware stays, idle.
    let flown = Instant::now();
    while run.firmware_results().is_empty() && flown.elapsed() < Duration::from_secs(240) {
        assert!(run.firmware_running(), "{}", run.log("firmware.log"));
        gs.recv(Duration::from_millis(200));
    }
    let results = run.firmware_results();
    let fw = results
        .first()
        .unwrap_or_else(|| panic!("no HESTIA_RESULT:\n{}", run.log("firmware.log")));
    assert!(fw.ok, "{fw:#?}");
    assert!(fw.views_taken >= 2, "{fw:#?}");
    note(&format!(
        "served mission: {} views, {:.1} s, reason {:?}",
        fw.views_taken,
        flown.elapsed().as_secs_f64(),
        fw.reason
    ));
    let idle = Instant::now();
    let mut beats_after = 0;
    while idle.elapsed() < Duration::from_secs(3) {
        for r in gs.recv(Duration::from_millis(100)) {
            if from(&r) == COMPANION && matches!(r.message, MavMessage::HEARTBEAT(_)) {
                beats_after += 1;
            }
        }
    }
    assert!(
        run.firmware_running(),
        "the firmware exited after the mission"
    );
    assert!(beats_after >= 2, "no idle heartbeat after the mission");
    assert_eq!(run.firmware_results().len(), 1);
    let report = run.vehicle_report();
    assert!(report.landed, "{report:#?}");
    assert!(report.views_captured >= 2, "{report:#?}");
    assert_eq!(report.setpoint_violations, 0, "{report:#?}");
    run.keep_if_asked();
}

#[test]
fn hestia_flash_uploads_activates_and_reports_the_models_hash() {
    let _one = serial();
    let run = serve(2);
    let url = run.connect().unwrap();
    let model = default_model();
    let sha = sha256_hex(&std::fs::read(&model).unwrap());

    let flash = |extra: &[&str]| {
        let t = Instant::now();
        let out = Command::new(bin("hestia"))
            .arg("flash")
            .args(extra)
            .args(["--connect", &url])
            .output()
            .expect("run hestia flash");
        let stdout = String::from_utf8_lossy(&out.stdout).to_string();
        assert!(
            out.status.success(),
            "hestia flash {extra:?} failed:\n{stdout}\n{}\nfirmware log:\n{}",
            String::from_utf8_lossy(&out.stderr),
            run.log("firmware.log")
        );
        (stdout, t.elapsed())
    };
    let (stdout, took) = flash(&[model.to_str().unwrap()]);
    assert!(stdout.contains(&format!("sha256 {sha}")), "{stdout}");
    assert!(
        stdout.contains("sha256 matches the uploaded file"),
        "{stdout}"
    );
    let uploaded = stdout
        .lines()
        .find(|l| l.starts_with("uploaded "))
        .unwrap_or("");
    note(&format!(
        "hestia flash {} ({} bytes): {:.1} s in all; {uploaded}",
        model.display(),
        std::fs::metadata(&model).unwrap().len(),
        took.as_secs_f64()
    ));

    let (status, _) = flash(&["--status"]);
    assert!(status.contains(&format!("sha256 {sha}")), "{status}");
    assert!(status.contains("active: model "), "{status}");
    run.keep_if_asked();
}

/// `len` bytes that do not compress or repeat (SplitMix64).
fn random_bytes(len: usize, seed: u64) -> Vec<u8> {
    let mut z = seed;
    let mut out = Vec::with_capacity(len + 8);
    while out.len() < len {
        z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut x = z;
        x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        out.extend_from_slice(&(x ^ (x >> 31)).to_le_bytes());
    }
    out.truncate(len);
    out
}

fn upload(to: std::net::SocketAddr, path: &str, bytes: &[u8]) -> UploadReport {
    let link = Link::open(Endpoint::UdpOut(to), GCS_SYSTEM, GCS_COMPONENT).unwrap();
    let mut client = FtpClient::new(
        link,
        (GCS_SYSTEM, GCS_COMPONENT),
        COMPANION,
        FtpOptions::default(),
    );
    client
        .upload(path, bytes, &mut |_| {})
        .unwrap_or_else(|e| panic!("upload of {path}: {e}"))
}

#[test]
fn a_5_mb_upload_survives_20_percent_loss_each_way() {
    let _one = serial();
    let run = serve(2);
    let gcs = run.gcs().unwrap();
    let bytes = random_bytes(5 << 20, 42);
    let crc = ftp_crc32(&bytes);
    let uploads = run.dir.path().join("state").join("models");

    let clean = upload(gcs, "/clean.bin", &bytes);
    assert_eq!(clean.crc32, crc);
    note(&format!(
        "5 MiB upload, no loss: {:.2} s, {:.0} KiB/s, {} writes ({} resent)",
        clean.elapsed.as_secs_f64(),
        clean.rate() / 1024.0,
        clean.writes_sent,
        clean.retransmits
    ));

    let proxy = LossyProxy::start("127.0.0.1:0".parse().unwrap(), gcs, 0.2, 2024).unwrap();
    let lossy = upload(proxy.local_addr(), "/lossy.bin", &bytes);
    let (up, down) = (
        proxy.counts().upstream.get(),
        proxy.counts().downstream.get(),
    );
    assert_eq!(lossy.crc32, crc);
    note(&format!(
        "5 MiB upload, 20% loss each way: {:.2} s, {:.0} KiB/s, {} writes ({} resent); \
         proxy dropped {} of {} datagrams up, {} of {} down",
        lossy.elapsed.as_secs_f64(),
        lossy.rate() / 1024.0,
        lossy.writes_sent,
        lossy.retransmits,
        up.1,
        up.0 + up.1,
        down.1,
        down.0 + down.1
    ));
    assert!(
        up.1 > 0 && down.1 > 0,
        "the proxy lost nothing: {up:?} {down:?}"
    );
    for name in ["clean.bin", "lossy.bin"] {
        let on_disk = std::fs::read(uploads.join(name)).unwrap();
        assert!(on_disk == bytes, "{name} differs from what was sent");
    }
    run.keep_if_asked();
}

#[test]
fn a_keyed_served_pair_takes_a_keyed_flash_and_ignores_an_unkeyed_one() {
    let _one = serial();
    let dir = tempfile::tempdir().unwrap();
    let key = dir.path().join("signing.key");
    std::fs::write(&key, format!("{}\n", "5a".repeat(32))).unwrap();
    let mut o = RunOpts::new(Flavour::ArduPilot, 2);
    o.serve = Some(0);
    o.key = Some(key.clone());
    let run = Run::start(&o);
    let url = run.connect().unwrap();
    assert_ne!(
        url.trim_start_matches("udpout:").parse().ok(),
        run.gcs(),
        "keyed, the ground station talks to the firmware's own ground link"
    );
    let flash = |args: &[&str]| {
        Command::new(bin("hestia"))
            .arg("flash")
            .args(args)
            .args(["--connect", &url])
            .output()
            .expect("run hestia flash")
    };
    let model = default_model();
    let sha = sha256_hex(&std::fs::read(&model).unwrap());
    let keyed = flash(&[model.to_str().unwrap(), "--key", key.to_str().unwrap()]);
    let stdout = String::from_utf8_lossy(&keyed.stdout);
    assert!(
        keyed.status.success() && stdout.contains(&format!("sha256 {sha}")),
        "{stdout}\n{}\nfirmware log:\n{}",
        String::from_utf8_lossy(&keyed.stderr),
        run.log("firmware.log")
    );
    let unkeyed = flash(&["--status"]);
    assert!(
        !unkeyed.status.success(),
        "an unsigned flash must get no answer: {}",
        String::from_utf8_lossy(&unkeyed.stdout)
    );
    let log = run.log("firmware.log");
    assert!(log.contains("ground link"), "{log}");
    run.keep_if_asked();
}
