//! Harness for the end-to-end tests: real `hestia-vehicle` and `hestia-firmware`
//! processes on loopback, started by the SITL launcher
//! ([`hestia_sitl::Sitl`]) and followed through the vehicle's typed events.
//!
//! The binaries are taken from the cargo target folder this test runs from; `cargo test
//! --workspace` builds them (with `cargo test -p hestia-e2e` alone, build them first:
//! `cargo build -p hestia-sim -p hestia-firmware -p hestia-host --bins`).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitStatus;
use std::sync::mpsc::RecvTimeoutError;
use std::time::{Duration, Instant};

pub mod proxy;
pub mod tap;

use hestia_firmware::report::Report as FirmwareReport;
pub use hestia_sim::vehicle::{Flavour, Report, VehicleEvent};
use hestia_sitl::{Sitl, SitlOptions};
pub use hestia_sitl::{firmware_toml, vehicle_flags};
pub use proxy::{Impairment, LossyProxy};

/// The path of a workspace binary, or a panic saying how to build it.
/// `HESTIA_VEHICLE`, `HESTIA_FIRMWARE` or `HESTIA` override the path.
pub fn bin(name: &str) -> PathBuf {
    let var = name.to_ascii_uppercase().replace('-', "_");
    if let Some(p) = std::env::var_os(var) {
        return PathBuf::from(p);
    }
    let exe = std::env::current_exe().expect("test executable path");
    // target/<profile>/deps/<test> -> target/<profile>/<name>
    let dir = exe.parent().and_then(Path::parent).expect("target folder");
    let p = dir.join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
    assert!(
        p.is_file(),
        "{} is missing: run `cargo build -p hestia-sim -p hestia-firmware -p hestia-host --bins` (or `cargo test --workspace`)",
        p.display()
    );
    p
}

/// Simulated seconds per real second in the tests: fast enough for CI, slow enough that
/// the firmware's 20 Hz setpoint stream stays above PX4's 2 Hz (simulated) requirement.
pub const SPEEDUP: f64 = 4.0;

/// How long the vehicle gets to write its report once asked to stop.
const REPORT_GRACE: Duration = Duration::from_secs(20);

/// How a run is set up.
#[derive(Debug, Clone)]
pub struct RunOpts {
    /// The autopilot the vehicle imitates.
    pub autopilot: Flavour,
    /// View budget.
    pub views: usize,
    /// Planner name.
    pub planner: String,
    /// Extra vehicle flags.
    pub vehicle_args: Vec<String>,
    /// ONNX model for the `policy` planner.
    pub model: Option<PathBuf>,
    /// Serve mode: the vehicle's ground-station port (0: a free one) and the firmware
    /// idle until a ground station starts a mission.
    pub serve: Option<u16>,
    /// A signing key file: the firmware keyed, with its own ground link.
    pub key: Option<std::path::PathBuf>,
    /// The companion's link to the vehicle through an impairing proxy: (companion to
    /// vehicle, vehicle to companion).
    pub link: Option<(Impairment, Impairment)>,
    /// More firmware config lines (after the `[planner]` keys).
    pub firmware_toml: Vec<String>,
    /// Simulated seconds per real second ([`SPEEDUP`] unless a test needs another).
    pub speedup: f64,
    /// The vehicle's simulated camera (the firmware configured for it).
    pub camera: hestia_sim::profile::CameraProfile,
}

impl RunOpts {
    /// A frontier mission of `views` views.
    pub fn new(autopilot: Flavour, views: usize) -> Self {
        Self {
            autopilot,
            views,
            planner: "frontier".into(),
            vehicle_args: Vec::new(),
            model: None,
            serve: None,
            key: None,
            link: None,
            firmware_toml: Vec::new(),
            speedup: SPEEDUP,
            camera: hestia_sim::profile::CameraProfile::Paper,
        }
    }
}

/// A running pair of processes (killed when dropped).
#[derive(Debug)]
pub struct Run {
    /// The pair; declared before `dir` so the processes die before their folder goes.
    sitl: Sitl,
    /// The impairing proxy between them, if asked for.
    pub proxy: Option<LossyProxy>,
    /// Logs, config and report.
    pub dir: tempfile::TempDir,
    /// Every event seen so far.
    pub seen: Vec<VehicleEvent>,
    /// The vehicle's MAVLink address.
    pub mavlink: String,
}

impl Run {
    /// Starts the vehicle, waits for its ports, then starts the firmware.
    pub fn start(o: &RunOpts) -> Run {
        let dir = tempfile::tempdir().expect("temp dir");
        let mut proxy = None;
        let route = |vehicle: &str| -> anyhow::Result<String> {
            let Some((up, down)) = o.link else {
                return Ok(vehicle.to_string());
            };
            let p = LossyProxy::impaired("127.0.0.1:0".parse()?, vehicle.parse()?, up, down, 2026)?;
            let via = p.local_addr().to_string();
            proxy = Some(p);
            Ok(via)
        };
        let options = SitlOptions {
            vehicle_bin: bin("hestia-vehicle"),
            firmware_bin: bin("hestia-firmware"),
            dir: dir.path().to_path_buf(),
            scene: Default::default(),
            autopilot: o.autopilot,
            speedup: o.speedup,
            vehicle_args: o.vehicle_args.clone(),
            body_radius_m: hestia_sitl::DEFAULT_BODY_RADIUS_M,
            planner: o.planner.clone(),
            model: o.model.clone(),
            views: o.views,
            firmware_toml: o.firmware_toml.clone(),
            camera: o.camera,
            serve: o.serve,
            key: o.key.clone(),
        };
        let sitl = Sitl::launch_via(&options, route).unwrap_or_else(|e| {
            let log = std::fs::read_to_string(dir.path().join("vehicle.log")).unwrap_or_default();
            panic!("starting the SITL pair: {e:#}\nvehicle log:\n{log}")
        });
        let mavlink = sitl.mavlink().to_string();
        Run {
            sitl,
            proxy,
            dir,
            seen: Vec::new(),
            mavlink,
        }
    }

    /// Flies a whole mission: starts the pair, waits up to `timeout` for the firmware to
    /// exit successfully, and checks what every completed mission must show: at least
    /// `o.views` views, landed, no setpoint outside the safe box.
    pub fn fly(o: &RunOpts, timeout: Duration) -> Flown {
        let (status, flown) = Run::run_to_end(o, timeout);
        let (report, log) = (&flown.report, &flown.log);
        assert!(
            status.is_some_and(|s| s.success()),
            "firmware failed ({status:?}):\n{log}"
        );
        assert!(report.views_captured as usize >= o.views, "{report:#?}");
        assert!(report.landed, "{report:#?}");
        assert_eq!(report.setpoint_violations, 0, "{report:#?}");
        flown
    }

    /// Runs a mission to its end, whatever it is: starts the pair, waits up to `timeout`
    /// for the firmware to exit, and returns its exit status with what both sides said.
    pub fn run_to_end(o: &RunOpts, timeout: Duration) -> (Option<ExitStatus>, Flown) {
        let mut run = Run::start(o);
        let status = run.wait_firmware(timeout);
        let log = run.log("firmware.log");
        let fw = run
            .firmware_result()
            .unwrap_or_else(|| panic!("no HESTIA_RESULT line:\n{log}"));
        let report = run.vehicle_report();
        (
            status,
            Flown {
                run,
                report,
                log,
                fw,
            },
        )
    }

    /// Waits for an event matching `pred`.
    pub fn wait_event(
        &mut self,
        timeout: Duration,
        pred: impl Fn(&VehicleEvent) -> bool,
    ) -> Option<VehicleEvent> {
        let end = Instant::now() + timeout;
        while let Some(left) = end.checked_duration_since(Instant::now()) {
            match self.sitl.next_event(left.min(Duration::from_millis(100))) {
                Ok(e) => {
                    self.seen.push(e.clone());
                    if pred(&e) {
                        return Some(e);
                    }
                }
                Err(RecvTimeoutError::Timeout) => {
                    if !self.sitl.firmware_running() && !self.sitl.vehicle_running() {
                        return None;
                    }
                }
                Err(RecvTimeoutError::Disconnected) => return None,
            }
        }
        None
    }

    /// Waits for the view-`k` capture event.
    pub fn wait_view(&mut self, k: u64, timeout: Duration) -> Option<VehicleEvent> {
        self.wait_event(
            timeout,
            |e| matches!(e, VehicleEvent::Capture { view, .. } if u64::from(*view) >= k),
        )
    }

    /// Waits for the firmware to exit.
    pub fn wait_firmware(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let seen = &mut self.seen;
        self.sitl
            .wait_firmware(timeout, |e| seen.push(e.clone()))
            .ok()
            .flatten()
    }

    /// Kills the firmware outright (SIGKILL), as a crash would.
    pub fn kill_firmware(&mut self) {
        self.sitl.kill_firmware();
    }

    /// Kills the vehicle outright (no report).
    pub fn kill_vehicle(&mut self) {
        self.sitl.kill_vehicle();
    }

    /// Stops the vehicle's process for `pause`, then lets it run on.
    pub fn pause_vehicle(&mut self, pause: Duration) {
        self.sitl.pause_vehicle(pause);
    }

    /// Whether the firmware is still running.
    pub fn firmware_running(&mut self) -> bool {
        self.sitl.firmware_running()
    }

    /// The `--connect` URL of the vehicle's ground-station port (serve mode).
    pub fn connect(&self) -> Option<String> {
        self.sitl.connect()
    }

    /// The ground-station port's address (serve mode).
    pub fn gcs(&self) -> Option<std::net::SocketAddr> {
        self.sitl.gcs().and_then(|g| g.parse().ok())
    }

    /// Every mission report the firmware printed so far.
    pub fn firmware_results(&self) -> Vec<FirmwareReport> {
        self.sitl.firmware_results()
    }

    /// Stops the vehicle through its lifeline and returns its report.
    pub fn vehicle_report(&mut self) -> Report {
        match self.sitl.finish(REPORT_GRACE) {
            Ok(f) => f.vehicle,
            Err(e) => panic!("{e:#}\nvehicle log:\n{}", self.log("vehicle.log")),
        }
    }

    /// The firmware's `HESTIA_RESULT {json}` line (its mission report), if printed.
    pub fn firmware_result(&self) -> Option<FirmwareReport> {
        self.sitl.firmware_result()
    }

    /// A log's text.
    pub fn log(&self, name: &str) -> String {
        self.sitl.log(name)
    }

    /// Keeps the folder for inspection when `HESTIA_E2E_KEEP` is set; prints where.
    pub fn keep_if_asked(mut self) {
        if std::env::var_os("HESTIA_E2E_KEEP").is_some() {
            self.dir.disable_cleanup(true);
            eprintln!("kept {}", self.dir.path().display());
        }
    }
}

/// What [`Run::fly`] leaves: the finished run, the vehicle's report, the firmware's log
/// and its `HESTIA_RESULT` line.
#[derive(Debug)]
pub struct Flown {
    /// The finished run (its folder, for `keep_if_asked`).
    pub run: Run,
    /// The vehicle's report.
    pub report: Report,
    /// The firmware's log.
    pub log: String,
    /// The firmware's mission report.
    pub fw: FirmwareReport,
}

/// Listens on `addr` (the dead vehicle's port) for `dur` and returns, for each MAVLink
/// message that commands the vehicle (setpoints, commands, gimbal, mode), how long after
/// the start it arrived.
pub fn commands_heard(addr: &str, dur: Duration) -> Vec<(Duration, String)> {
    use mavlink::dialects::ardupilotmega::MavMessage;
    let sock = std::net::UdpSocket::bind(addr).expect("bind the vehicle's port");
    sock.set_read_timeout(Some(Duration::from_millis(50)))
        .unwrap();
    let start = Instant::now();
    let mut out = Vec::new();
    let mut buf = [0u8; 65536];
    while start.elapsed() < dur {
        let Ok(n) = sock.recv(&mut buf) else { continue };
        let mut r = mavlink::MavlinkReader::new(&buf[..n]);
        while let Ok((_, m)) = r.read_any_message::<MavMessage>() {
            let name = match &m {
                MavMessage::SET_POSITION_TARGET_LOCAL_NED(_) => "SET_POSITION_TARGET_LOCAL_NED",
                MavMessage::COMMAND_LONG(_) => "COMMAND_LONG",
                MavMessage::COMMAND_INT(_) => "COMMAND_INT",
                MavMessage::GIMBAL_MANAGER_SET_PITCHYAW(_) => "GIMBAL_MANAGER_SET_PITCHYAW",
                #[allow(deprecated)]
                MavMessage::SET_MODE(_) => "SET_MODE",
                _ => continue,
            };
            out.push((start.elapsed(), name.to_string()));
        }
    }
    out
}

/// The last `HESTIA_RESULT {json}` line of a firmware log.
pub fn firmware_result(log: &str) -> Option<FirmwareReport> {
    hestia_firmware::report::last_result(log)
}

/// `hestia replay FILE ARGS`: its success, and its stdout and stderr.
pub fn replay(file: &Path, args: &[&str]) -> (bool, String) {
    let out = std::process::Command::new(bin("hestia"))
        .arg("replay")
        .arg(file)
        .args(args)
        .output()
        .expect("run hestia replay");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    (
        out.status.success(),
        format!("{stdout}{}", String::from_utf8_lossy(&out.stderr)),
    )
}

/// The one flight recording (`.mcap`) in `dir`.
pub fn recording_in(dir: &Path) -> PathBuf {
    let files: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    files[0].clone()
}

/// Writes `s` to stderr (test output) with a prefix; used to record measured figures.
pub fn note(s: &str) {
    let _ = writeln!(std::io::stderr(), "[e2e] {s}");
}

/// One run at a time: each spawns two processes that want a core each, and CI has two.
pub fn serial() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

/// Rewrites the recording `from` into `to` with `alter` applied to the depths of view
/// `view`'s frame (everything else copied as it was): a recording whose frame was
/// tampered with, for replay to catch.
pub fn alter_depth(
    from: &Path,
    to: &Path,
    view: usize,
    alter: impl Fn(&mut [f32]),
) -> anyhow::Result<()> {
    use foxglove::messages::RawImage;
    use prost::Message as _;
    let bytes = std::fs::read(from)?;
    let mut out = mcap::WriteOptions::new()
        .compression(None)
        .create(std::io::BufWriter::new(std::fs::File::create(to)?))?;
    for r in mcap::read::LinearReader::new(&bytes)? {
        match r? {
            mcap::records::Record::Metadata(m) => out.write_metadata(&m)?,
            mcap::records::Record::Attachment { header, data, .. } => {
                out.attach(&mcap::Attachment {
                    log_time: header.log_time,
                    create_time: header.create_time,
                    name: header.name,
                    media_type: header.media_type,
                    data,
                })?
            }
            _ => {}
        }
    }
    let mut depth = 0;
    for m in mcap::MessageStream::new(&bytes)? {
        let mut m = m?;
        if m.channel.topic == hestia_firmware::recorder::schema::DEPTH_TOPIC {
            depth += 1;
            if depth == view {
                let mut image = RawImage::decode(m.data.as_ref())?;
                let mut d: Vec<f32> = image
                    .data
                    .chunks_exact(4)
                    .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                    .collect();
                alter(&mut d);
                image.data = d.iter().flat_map(|x| x.to_le_bytes()).collect();
                m.data = image.encode_to_vec().into();
            }
        }
        out.write(&m)?;
    }
    anyhow::ensure!(depth >= view, "the recording has {depth} views, not {view}");
    out.finish()?;
    Ok(())
}
