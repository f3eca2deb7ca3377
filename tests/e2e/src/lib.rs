//! Harness for the end-to-end tests: real `hestia-vehicle` and `hestia-firmware`
//! processes on loopback, followed through the vehicle's JSON event lines.
//!
//! The binaries are taken from the cargo target folder this test runs from; `cargo test
//! --workspace` builds them (with `cargo test -p hestia-e2e` alone, build them first:
//! `cargo build -p hestia-sim -p hestia-firmware -p hestia-host --bins`).

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, ExitStatus, Stdio};
use std::sync::mpsc::{self, Receiver};
use std::time::{Duration, Instant};

pub use hestia_sim::vehicle::sitl::{firmware_toml, vehicle_flags};
use serde_json::Value;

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

/// How a run is set up.
#[derive(Debug, Clone)]
pub struct RunOpts {
    /// ardupilot or px4.
    pub autopilot: &'static str,
    /// View budget.
    pub views: usize,
    /// Planner name.
    pub planner: String,
    /// Extra vehicle flags.
    pub vehicle_args: Vec<String>,
    /// ONNX model for the `policy` planner.
    pub model: Option<PathBuf>,
}

impl RunOpts {
    /// A frontier mission of `views` views.
    pub fn new(autopilot: &'static str, views: usize) -> Self {
        Self {
            autopilot,
            views,
            planner: "frontier".into(),
            vehicle_args: Vec::new(),
            model: None,
        }
    }
}

/// A running pair of processes.
#[derive(Debug)]
pub struct Run {
    /// Logs, config and report.
    pub dir: tempfile::TempDir,
    vehicle: Child,
    firmware: Child,
    lifeline: Option<ChildStdin>,
    events: Receiver<Value>,
    /// Every event seen so far.
    pub seen: Vec<Value>,
    /// The vehicle's MAVLink address.
    pub mavlink: String,
}

impl Run {
    /// Starts the vehicle, waits for its ports, then starts the firmware.
    pub fn start(o: &RunOpts) -> Run {
        let dir = tempfile::tempdir().expect("temp dir");
        let report = dir.path().join("vehicle-report.json");
        let mut vehicle = Command::new(bin("hestia-vehicle"))
            .args([
                "--mavlink=127.0.0.1:0",
                "--camera=127.0.0.1:0",
                "--stdin-lifeline",
            ])
            .arg(format!("--autopilot={}", o.autopilot))
            .arg(format!("--speedup={SPEEDUP}"))
            .arg("--report")
            .arg(&report)
            .args(vehicle_flags())
            .args(&o.vehicle_args)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(dir.path().join("vehicle.log")).unwrap())
            .spawn()
            .expect("start hestia-vehicle");
        let lifeline = vehicle.stdin.take();
        let out = vehicle.stdout.take().unwrap();
        let (tx, events) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                if let Ok(v) = serde_json::from_str::<Value>(&line)
                    && tx.send(v).is_err()
                {
                    break;
                }
            }
        });
        let ready = events
            .recv_timeout(Duration::from_secs(60))
            .expect("vehicle ready event");
        let mavlink = ready["mavlink"]
            .as_str()
            .expect("mavlink address")
            .to_string();
        let camera = ready["camera"]
            .as_str()
            .expect("camera address")
            .to_string();
        let config = dir.path().join("firmware.toml");
        std::fs::write(
            &config,
            firmware_toml(
                &mavlink,
                &camera,
                &o.planner,
                o.model.as_deref(),
                o.views,
                &[],
            ),
        )
        .unwrap();
        let log = std::fs::File::create(dir.path().join("firmware.log")).unwrap();
        let firmware = Command::new(bin("hestia-firmware"))
            .arg("--config")
            .arg(&config)
            .stdout(log.try_clone().unwrap())
            .stderr(log)
            .spawn()
            .expect("start hestia-firmware");
        Run {
            dir,
            vehicle,
            firmware,
            lifeline,
            events,
            seen: vec![ready],
            mavlink,
        }
    }

    /// Flies a whole mission: starts the pair, waits up to `timeout` for the firmware to
    /// exit successfully, and checks what every completed mission must show: at least
    /// `o.views` views, landed, no setpoint outside the safe box.
    pub fn fly(o: &RunOpts, timeout: Duration) -> Flown {
        let mut run = Run::start(o);
        let status = run.wait_firmware(timeout);
        let log = run.log("firmware.log");
        assert!(
            status.is_some_and(|s| s.success()),
            "firmware failed ({status:?}):\n{log}"
        );
        let report = run.vehicle_report();
        assert!(
            report["views_captured"].as_u64().unwrap_or(0) >= o.views as u64,
            "{report:#}"
        );
        assert_eq!(report["landed"], true, "{report:#}");
        assert_eq!(report["setpoint_violations"], 0, "{report:#}");
        let fw = run
            .firmware_result()
            .unwrap_or_else(|| panic!("no HESTIA_RESULT line:\n{log}"));
        Flown {
            run,
            report,
            log,
            fw,
        }
    }

    /// Waits for an event matching `pred`.
    pub fn wait_event(
        &mut self,
        timeout: Duration,
        pred: impl Fn(&Value) -> bool,
    ) -> Option<Value> {
        let end = Instant::now() + timeout;
        while let Some(left) = end.checked_duration_since(Instant::now()) {
            match self
                .events
                .recv_timeout(left.min(Duration::from_millis(100)))
            {
                Ok(v) => {
                    self.seen.push(v.clone());
                    if pred(&v) {
                        return Some(v);
                    }
                }
                Err(mpsc::RecvTimeoutError::Timeout) => {
                    if matches!(self.firmware.try_wait(), Ok(Some(_)))
                        && matches!(self.vehicle.try_wait(), Ok(Some(_)))
                    {
                        return None;
                    }
                }
                Err(mpsc::RecvTimeoutError::Disconnected) => return None,
            }
        }
        None
    }

    /// Waits for the view-`k` capture event.
    pub fn wait_view(&mut self, k: u64, timeout: Duration) -> Option<Value> {
        self.wait_event(timeout, |e| {
            e["event"] == "capture" && e["view"].as_u64() >= Some(k)
        })
    }

    /// Waits for the firmware to exit.
    pub fn wait_firmware(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let end = Instant::now() + timeout;
        while Instant::now() < end {
            if let Ok(Some(s)) = self.firmware.try_wait() {
                return Some(s);
            }
            while let Ok(v) = self.events.try_recv() {
                self.seen.push(v);
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        None
    }

    /// Kills the vehicle outright (no report).
    pub fn kill_vehicle(&mut self) {
        let _ = self.vehicle.kill();
        let _ = self.vehicle.wait();
    }

    /// Whether the firmware is still running.
    pub fn firmware_running(&mut self) -> bool {
        matches!(self.firmware.try_wait(), Ok(None))
    }

    /// Stops the vehicle through its lifeline and returns its report.
    pub fn vehicle_report(&mut self) -> Value {
        std::thread::sleep(Duration::from_millis(300));
        self.lifeline = None;
        let end = Instant::now() + Duration::from_secs(20);
        while matches!(self.vehicle.try_wait(), Ok(None)) && Instant::now() < end {
            std::thread::sleep(Duration::from_millis(50));
        }
        let p = self.dir.path().join("vehicle-report.json");
        let text = std::fs::read_to_string(&p).unwrap_or_else(|e| {
            panic!(
                "{}: {e}\nvehicle log:\n{}",
                p.display(),
                self.log("vehicle.log")
            )
        });
        serde_json::from_str(&text).expect("report JSON")
    }

    /// The firmware's `HESTIA_RESULT {json}` line (its mission report), if printed.
    pub fn firmware_result(&self) -> Option<Value> {
        firmware_result(&self.log("firmware.log"))
    }

    /// A log's text.
    pub fn log(&self, name: &str) -> String {
        std::fs::read_to_string(self.dir.path().join(name)).unwrap_or_default()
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
    pub report: Value,
    /// The firmware's log.
    pub log: String,
    /// The firmware's mission report.
    pub fw: Value,
}

impl Drop for Run {
    fn drop(&mut self) {
        for c in [&mut self.firmware, &mut self.vehicle] {
            if matches!(c.try_wait(), Ok(None)) {
                let _ = c.kill();
            }
            let _ = c.wait();
        }
    }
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
pub fn firmware_result(log: &str) -> Option<Value> {
    log.lines()
        .rev()
        .find_map(|l| l.strip_prefix("HESTIA_RESULT "))
        .and_then(|j| serde_json::from_str(j).ok())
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
