//! The SITL launcher: `hestia-vehicle` and `hestia-firmware` as child processes on
//! loopback, started in the one order that works, followed through typed events, and
//! killed when the handle goes.
//!
//! [`Sitl::launch`] starts the vehicle on free ports, reads its `ready` line, writes the
//! firmware's config for those ports ([`firmware_toml`]) and starts the firmware. Everything
//! lands in [`SitlOptions::dir`]:
//! - `vehicle.log`: the vehicle's stderr; `vehicle-events.jsonl`: its stdout lines;
//! - `vehicle-report.json`: its final [`Report`];
//! - `firmware.toml`: the config; `firmware.log`: the firmware's stdout and stderr, with
//!   one `HESTIA_RESULT` line ([`FirmwareReport`]) per mission flown.
//!
//! A crash (the vehicle's body touching the scene, `hestia-vehicle --body-radius`) is
//! kept as the vehicle's events go by, whoever reads them: [`Sitl::crash`] during the
//! run, [`Finished::crash`] after it.
//!
//! A scripted run starts the firmware with `--start`: it flies one mission and exits. In
//! serve mode ([`SitlOptions::serve`]) it starts without, and waits idle for a ground
//! station, which reaches it through the vehicle's ground-station port ([`Sitl::connect`]).

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, ExitStatus, Stdio};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
pub use hestia_report::Report as FirmwareReport;

use crate::{firmware_toml, vehicle_flags, with_lines};
use hestia_sim::dataset::SceneArgs;
use hestia_sim::profile::CameraProfile;
use hestia_sim::vehicle::{Crash, Flavour, Report, VehicleEvent};

/// How long the vehicle may take to load its scene and bind its ports.
pub const READY_TIMEOUT: Duration = Duration::from_secs(60);

/// What to start.
#[derive(Debug, Clone)]
pub struct SitlOptions {
    /// The `hestia-vehicle` binary.
    pub vehicle_bin: PathBuf,
    /// The `hestia-firmware` binary.
    pub firmware_bin: PathBuf,
    /// An existing folder for the config, the logs and the reports.
    pub dir: PathBuf,
    /// The scene the vehicle renders.
    pub scene: SceneArgs,
    /// The autopilot the vehicle imitates.
    pub autopilot: Flavour,
    /// Simulated seconds per real second.
    pub speedup: f64,
    /// More vehicle flags, after the pairing's ([`vehicle_flags`]) and the scene's.
    pub vehicle_args: Vec<String>,
    /// The vehicle's body radius (m) for its crash check (`hestia-vehicle
    /// --body-radius`); [`DEFAULT_BODY_RADIUS_M`](hestia_sim::vehicle::collision::DEFAULT_BODY_RADIUS_M)
    /// by default. The firmware config's `safety.vehicle_radius_m` is the value meant for
    /// it. A `--body-radius` in [`Self::vehicle_args`] wins.
    pub body_radius_m: f32,
    /// The planner the firmware flies.
    pub planner: String,
    /// Its ONNX model (`policy`).
    pub model: Option<PathBuf>,
    /// View budget.
    pub views: usize,
    /// More lines for the firmware's config, after the `[planner]` keys.
    pub firmware_toml: Vec<String>,
    /// The simulated camera: the vehicle renders and degrades its frames
    /// (`--camera-profile`) and the firmware's `[camera.intrinsics]` are its.
    pub camera: CameraProfile,
    /// Serve mode: the vehicle's ground-station UDP port on loopback (0: a free one), and
    /// the firmware started idle, without `--start`. `None`: a scripted run.
    pub serve: Option<u16>,
    /// A MAVLink 2 signing key file: the firmware is keyed with it and given its own
    /// ground link on a free loopback port (keyed, a shared link would need the
    /// autopilot's telemetry signed, and the mock's is not), which [`Sitl::connect`]
    /// then names.
    pub key: Option<PathBuf>,
}

/// The firmware's `[camera.intrinsics]` for a simulated camera (none for the paper's:
/// the config's default).
fn camera_lines(camera: CameraProfile) -> Result<Vec<String>> {
    if camera == CameraProfile::Paper {
        return Ok(Vec::new());
    }
    let keys = toml::to_string(&camera.intrinsics())?;
    Ok(std::iter::once("[camera.intrinsics]".to_string())
        .chain(keys.lines().map(String::from))
        .collect())
}

/// Simulated seconds a serving vehicle runs for at most: a served pair runs until it is
/// stopped, not for the hour a scripted run may take.
const SERVE_MAX_TIME_S: f64 = 1e9;

/// A child process, killed (if still running) and reaped when dropped.
#[derive(Debug)]
struct Proc(Child);

impl Proc {
    fn running(&mut self) -> bool {
        matches!(self.0.try_wait(), Ok(None))
    }

    fn kill(&mut self) {
        if self.running() {
            let _ = self.0.kill();
        }
        let _ = self.0.wait();
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        self.kill();
    }
}

/// The running pair. Dropping it kills both (the firmware first).
#[derive(Debug)]
pub struct Sitl {
    firmware: Proc,
    vehicle: Proc,
    /// The vehicle's stdin: closing it asks the vehicle to stop and write its report.
    lifeline: Option<ChildStdin>,
    events: Receiver<VehicleEvent>,
    /// The crashes among the vehicle's events so far (it crashes at most once).
    crashes: Crashes,
    dir: PathBuf,
    mavlink: String,
    gcs: Option<String>,
    /// The firmware's own ground link (keyed runs).
    ground: Option<String>,
    camera: String,
    scene: String,
}

/// What a finished run left.
#[derive(Debug, Clone)]
pub struct Finished {
    /// The vehicle's report.
    pub vehicle: Report,
    /// The firmware's report, if it printed one.
    pub firmware: Option<FirmwareReport>,
    /// The vehicle's crash into the scene, if it crashed (from its report, else from its
    /// events): a failed run, whatever the firmware says.
    pub crash: Option<Crash>,
}

impl Sitl {
    /// Starts the vehicle, waits for its ports, writes the firmware's config and starts
    /// the firmware.
    pub fn launch(o: &SitlOptions) -> Result<Self> {
        Self::launch_via(o, |mavlink| Ok(mavlink.to_string()))
    }

    /// As [`Self::launch`], with the firmware pointed at `route(vehicle's MAVLink
    /// address)` instead: a proxy between the two (an impaired link, in the tests).
    pub fn launch_via(o: &SitlOptions, route: impl FnOnce(&str) -> Result<String>) -> Result<Self> {
        let (mut vehicle, events, crashes) = spawn_vehicle(o)?;
        let ready = events
            .recv_timeout(READY_TIMEOUT)
            .context("the vehicle did not start (see vehicle.log)")?;
        let VehicleEvent::Ready {
            mavlink,
            gcs,
            camera,
            scene,
            ..
        } = ready
        else {
            bail!("unexpected first vehicle event: {ready:?}");
        };
        if o.serve.is_some() && gcs.is_none() {
            bail!("the vehicle bound no ground-station port (is it older than --gcs?)");
        }
        let lifeline = vehicle.0.stdin.take();
        let ground = match &o.key {
            Some(_) => Some(free_udp_address()?),
            None => None,
        };
        let firmware = spawn_firmware(o, &route(&mavlink)?, &camera, ground.as_deref())?;
        Ok(Self {
            firmware,
            vehicle,
            lifeline,
            events,
            crashes,
            dir: o.dir.clone(),
            mavlink,
            gcs,
            ground,
            camera,
            scene,
        })
    }

    /// The folder of the config, logs and reports.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The vehicle's MAVLink address.
    pub fn mavlink(&self) -> &str {
        &self.mavlink
    }

    /// The vehicle's ground-station address (serve mode).
    pub fn gcs(&self) -> Option<&str> {
        self.gcs.as_deref()
    }

    /// What a ground station passes as `--connect` (serve mode): `udpout:` and the
    /// firmware's own ground link when it has one (keyed), else the vehicle's
    /// ground-station address, as the mavlink crate writes connection URLs.
    pub fn connect(&self) -> Option<String> {
        let to = self.ground.as_ref().or(self.gcs.as_ref());
        to.map(|g| format!("udpout:{g}"))
    }

    /// The vehicle's camera address.
    pub fn camera(&self) -> &str {
        &self.camera
    }

    /// The scene's name, as the vehicle gave it.
    pub fn scene(&self) -> &str {
        &self.scene
    }

    /// The next vehicle event, waiting at most `timeout`.
    pub fn next_event(&self, timeout: Duration) -> Result<VehicleEvent, RecvTimeoutError> {
        self.events.recv_timeout(timeout)
    }

    /// The vehicle's crash into the scene, if its events told of one so far (whether or
    /// not they were read through [`Self::next_event`] yet).
    pub fn crash(&self) -> Option<Crash> {
        self.crashes.lock().ok()?.first().cloned()
    }

    /// A vehicle event already received, if any.
    pub fn try_event(&self) -> Option<VehicleEvent> {
        self.events.try_recv().ok()
    }

    /// The firmware's exit status, if it exited.
    pub fn firmware_exit(&mut self) -> Result<Option<ExitStatus>> {
        Ok(self.firmware.0.try_wait()?)
    }

    /// Whether the firmware is still running.
    pub fn firmware_running(&mut self) -> bool {
        self.firmware.running()
    }

    /// Whether the vehicle is still running.
    pub fn vehicle_running(&mut self) -> bool {
        self.vehicle.running()
    }

    /// Asks the firmware to stop (SIGTERM: it ends a mission in flight as its shutdown
    /// does, and prints its report), waits up to `grace`, then kills it. Its exit status,
    /// if it exited by itself.
    pub fn stop_firmware(&mut self, grace: Duration) -> Result<Option<ExitStatus>> {
        if let Some(s) = self.firmware.0.try_wait()? {
            return Ok(Some(s));
        }
        let pid = rustix::process::Pid::from_child(&self.firmware.0);
        // It may have exited since: then there is nothing to signal.
        let _ = rustix::process::kill_process(pid, rustix::process::Signal::TERM);
        let end = Instant::now() + grace;
        while Instant::now() < end {
            if let Some(s) = self.firmware.0.try_wait()? {
                return Ok(Some(s));
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        self.firmware.kill();
        Ok(None)
    }

    /// Kills the firmware outright (SIGKILL: no shutdown, no report), as a crash would.
    pub fn kill_firmware(&mut self) {
        self.firmware.kill();
    }

    /// Kills the vehicle outright (it writes no report).
    pub fn kill_vehicle(&mut self) {
        self.vehicle.kill();
    }

    /// Stops the vehicle's process for `pause` (SIGSTOP, then SIGCONT), as a descheduled
    /// or swapped-out simulator would be: the fault-injection tests' stalled simulator.
    pub fn pause_vehicle(&mut self, pause: Duration) {
        use rustix::process::{Pid, Signal, kill_process};
        let pid = Pid::from_child(&self.vehicle.0);
        if kill_process(pid, Signal::STOP).is_ok() {
            std::thread::sleep(pause);
            let _ = kill_process(pid, Signal::CONT);
        }
    }

    /// Waits up to `timeout` for the firmware to exit, handing each vehicle event to
    /// `on_event` meanwhile; `None` when it was still running.
    pub fn wait_firmware(
        &mut self,
        timeout: Duration,
        mut on_event: impl FnMut(&VehicleEvent),
    ) -> Result<Option<ExitStatus>> {
        let start = Instant::now();
        loop {
            while let Some(e) = self.try_event() {
                on_event(&e);
            }
            if let Some(s) = self.firmware_exit()? {
                return Ok(Some(s));
            }
            if start.elapsed() > timeout {
                return Ok(None);
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Stops the vehicle through its lifeline (after a moment to settle: the landing
    /// disarm), waits up to `grace` for it to exit and reads its report and the
    /// firmware's.
    pub fn finish(&mut self, grace: Duration) -> Result<Finished> {
        std::thread::sleep(Duration::from_millis(300));
        self.lifeline = None;
        let end = Instant::now() + grace;
        while self.vehicle.running() && Instant::now() < end {
            std::thread::sleep(Duration::from_millis(50));
        }
        let vehicle = Report::read(&self.dir.join("vehicle-report.json"))?;
        let crash = vehicle.crash.clone().or_else(|| self.crash());
        Ok(Finished {
            vehicle,
            firmware: self.firmware_result(),
            crash,
        })
    }

    /// The firmware's log so far (stdout and stderr).
    pub fn firmware_log(&self) -> String {
        self.log("firmware.log")
    }

    /// The firmware's last `HESTIA_RESULT` line, read as its report.
    pub fn firmware_result(&self) -> Option<FirmwareReport> {
        hestia_report::last_result(&self.firmware_log())
    }

    /// Every `HESTIA_RESULT` line of the firmware so far, one per mission (a serving
    /// firmware flies several), read as reports; lines that do not parse are left out.
    pub fn firmware_results(&self) -> Vec<FirmwareReport> {
        self.firmware_log()
            .lines()
            .filter_map(hestia_report::parse_result_line)
            .collect()
    }

    /// A file of [`Self::dir`] as text (empty if missing).
    pub fn log(&self, name: &str) -> String {
        std::fs::read_to_string(self.dir.join(name)).unwrap_or_default()
    }
}

/// Whether `args` give the flag of `flag` (`--name=value`).
fn gives(args: &[String], flag: &str) -> bool {
    let name = |a: &str| a.split('=').next().unwrap_or("").to_string();
    args.iter().any(|a| name(a) == name(flag))
}

/// The crashes among the vehicle's events, kept by the thread that reads them.
type Crashes = Arc<Mutex<Vec<Crash>>>;

/// Starts the vehicle with its stdin as a lifeline; its stdout lines are copied to
/// `vehicle-events.jsonl` and sent on as events, its crashes kept aside too.
fn spawn_vehicle(o: &SitlOptions) -> Result<(Proc, Receiver<VehicleEvent>, Crashes)> {
    let mut cmd = Command::new(&o.vehicle_bin);
    cmd.args([
        "--mavlink=127.0.0.1:0",
        "--camera=127.0.0.1:0",
        "--stdin-lifeline",
    ])
    .arg(format!("--autopilot={}", o.autopilot))
    .arg(format!("--speedup={}", o.speedup))
    .arg("--report")
    .arg(o.dir.join("vehicle-report.json"))
    // A pairing flag the caller gives again is the caller's (clap refuses one twice).
    .args(
        vehicle_flags()
            .into_iter()
            .filter(|f| !gives(&o.vehicle_args, f)),
    )
    .args(o.scene.to_flags())
    .arg(format!("--camera-profile={}", o.camera));
    if let Some(port) = o.serve {
        cmd.arg(format!("--gcs=127.0.0.1:{port}"));
        // The caller's own time limit stands (clap refuses a flag given twice).
        if !o.vehicle_args.iter().any(|a| a.starts_with("--max-time")) {
            cmd.arg(format!("--max-time={SERVE_MAX_TIME_S}"));
        }
    }
    if !o
        .vehicle_args
        .iter()
        .any(|a| a.starts_with("--body-radius"))
    {
        cmd.arg(format!("--body-radius={}", o.body_radius_m));
    }
    cmd.args(&o.vehicle_args);
    let log = std::fs::File::create(o.dir.join("vehicle.log"))?;
    let mut vehicle = Proc(
        cmd.stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(log)
            .spawn()
            .with_context(|| format!("starting {}", o.vehicle_bin.display()))?,
    );
    let out = vehicle.0.stdout.take().context("vehicle stdout")?;
    let (tx, rx) = mpsc::channel();
    let crashes = Arc::new(Mutex::new(Vec::new()));
    let kept = Arc::clone(&crashes);
    let events_log = o.dir.join("vehicle-events.jsonl");
    std::thread::spawn(move || {
        let mut log = std::fs::File::create(events_log).ok();
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            if let Some(f) = log.as_mut() {
                let _ = writeln!(f, "{line}");
            }
            let Some(e) = VehicleEvent::parse(&line) else {
                continue;
            };
            if let VehicleEvent::Crash(c) = &e
                && let Ok(mut k) = kept.lock()
            {
                k.push(c.clone());
            }
            // The reader may be gone: the crashes are still kept, so keep reading.
            let _ = tx.send(e);
        }
    });
    Ok((vehicle, rx, crashes))
}

/// A loopback UDP address free a moment ago (the firmware binds it next).
fn free_udp_address() -> Result<String> {
    let s = std::net::UdpSocket::bind("127.0.0.1:0").context("finding a free UDP port")?;
    Ok(s.local_addr()?.to_string())
}

/// Writes the firmware's config for the vehicle at `mavlink` / `camera` (keyed, with its
/// ground link at `ground`) and starts it.
fn spawn_firmware(
    o: &SitlOptions,
    mavlink: &str,
    camera: &str,
    ground: Option<&str>,
) -> Result<Proc> {
    let config = o.dir.join("firmware.toml");
    let mut keyed = Vec::new();
    if let (Some(key), Some(ground)) = (&o.key, ground) {
        let key = std::path::absolute(key).unwrap_or_else(|_| key.clone());
        keyed.push("[mavlink]".to_string());
        keyed.push(format!(
            "signing_key_file = {}",
            toml::Value::from(key.display().to_string())
        ));
        keyed.push(format!("ground_endpoint = \"udpin:{ground}\""));
    }
    let toml = firmware_toml(
        mavlink,
        camera,
        &o.planner,
        o.model.as_deref(),
        o.views,
        &o.firmware_toml,
    )?;
    let toml = with_lines(&toml, &keyed)?;
    let toml = with_lines(&toml, &camera_lines(o.camera)?)?;
    std::fs::write(&config, toml).with_context(|| format!("writing {}", config.display()))?;
    let log = std::fs::File::create(o.dir.join("firmware.log"))?;
    let mut cmd = Command::new(&o.firmware_bin);
    cmd.arg("--config").arg(&config);
    if o.serve.is_none() {
        // A scripted run: fly at once, exit after the mission. Serving, it waits idle
        // for a ground station's start.
        cmd.arg("--start");
    }
    Ok(Proc(
        cmd.stdout(log.try_clone()?)
            .stderr(log)
            .spawn()
            .with_context(|| format!("starting {}", o.firmware_bin.display()))?,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The lines written for a simulated camera read back as its intrinsics, exactly.
    #[test]
    fn a_cameras_lines_are_its_intrinsics() {
        assert!(camera_lines(CameraProfile::Paper).unwrap().is_empty());
        for camera in [
            CameraProfile::D435,
            CameraProfile::D455,
            CameraProfile::OakD,
        ] {
            let text = camera_lines(camera).unwrap().join("\n");
            let table: toml::Table = toml::from_str(&text).unwrap();
            let k: hestia_core::Intrinsics =
                table["camera"]["intrinsics"].clone().try_into().unwrap();
            assert_eq!(k, camera.intrinsics(), "{camera}");
        }
    }
}
