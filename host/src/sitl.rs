//! `hestia sitl`: a software-in-the-loop mission with real processes on loopback.
//!
//! Starts `hestia-vehicle` (mock flight controller + SITL camera) and `hestia-firmware`
//! with the launcher of [`hestia_sitl`], follows the vehicle's events to
//! show progress, and scores the run from the vehicle's final report (ground-truth
//! coverage, landing, safe-box audit, crashes into the scene) and the firmware's. A crash
//! fails the run, whatever the firmware reports; the firmware is then stopped at once.
//! The binaries are looked up next to this executable (`HESTIA_VEHICLE` /
//! `HESTIA_FIRMWARE` override them).
//!
//! `--serve` starts the pair for a ground station instead: the firmware waits idle (no
//! `--start`), the vehicle routes a ground-station port to it, and the command prints the
//! `--connect` URL for `hestia flash` (or any MAVLink ground station) and runs until
//! Ctrl-C, SIGTERM, or the firmware's exit, printing each mission's result as it ends.

use std::path::{Path, PathBuf};
use std::process::ExitStatus;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Args;
use hestia_sim::dataset::SceneArgs;
use hestia_sim::vehicle::{Crash, Flavour, Report, VehicleEvent};
use hestia_sitl::{DEFAULT_BODY_RADIUS_M, FirmwareReport, Sitl, SitlOptions};

/// How long the vehicle gets to write its report once asked to stop.
const REPORT_GRACE: Duration = Duration::from_secs(10);

/// Flags of `hestia sitl`.
#[derive(Debug, Clone, Args)]
pub struct SitlArgs {
    /// The scene (passed on to the vehicle).
    #[command(flatten)]
    pub scene: SceneArgs,
    /// ardupilot or px4.
    #[arg(long, value_enum, default_value_t = Flavour::ArduPilot)]
    pub autopilot: Flavour,
    /// Planner the onboard program flies (frontier, orbit, random, policy, ...); default
    /// `policy` when a model is given or models/hestia-default.onnx exists, else `frontier`.
    #[arg(long)]
    pub planner: Option<String>,
    /// ONNX model for `--planner policy` (default: models/hestia-default.onnx).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// View budget.
    #[arg(long, default_value_t = 12)]
    pub views: usize,
    /// Simulated seconds per real second.
    #[arg(long, default_value_t = 4.0)]
    pub speedup: f64,
    /// Give up after this many real seconds.
    #[arg(long, default_value_t = 600.0)]
    pub timeout: f64,
    /// Keep the config, logs and reports in this folder (default: a temporary one).
    #[arg(long)]
    pub keep: Option<PathBuf>,
    /// Keep the firmware's flight recording (MCAP) of the mission in this folder, with the
    /// vehicle's ground truth beside it (`<name>.truth.json`), for `hestia replay`.
    #[arg(long, conflicts_with = "serve")]
    pub record: Option<PathBuf>,
    /// Reconstruct the object from the mission's recording into this folder (as
    /// `hestia reconstruct` does: cloud, mesh, COLMAP and nerfstudio datasets).
    #[arg(long, conflicts_with = "serve", value_name = "DIR")]
    pub reconstruct: Option<PathBuf>,
    /// Extra flag for `hestia-vehicle` (repeatable), e.g. `--vehicle-arg=--corrupt-every=3`,
    /// or an autopilot build's behaviours: `--vehicle-arg=--profile=ardupilot-4.0-stock`,
    /// `--autopilot px4 --vehicle-arg=--profile=px4-1.15` (`hestia-vehicle --help`).
    #[arg(long, allow_hyphen_values = true)]
    pub vehicle_arg: Vec<String>,
    /// Extra line for the firmware's TOML config (repeatable), merged into the written
    /// one: a line before any header is a `[planner]` key, and any section may be given,
    /// e.g. `--firmware-toml='[timeouts]' --firmware-toml='fly_s = 30'`.
    #[arg(long, allow_hyphen_values = true)]
    pub firmware_toml: Vec<String>,
    /// The vehicle's camera: `paper` (the paper's ideal one), or a stereo camera's
    /// resolution, field of view, range and depth errors (`d435`, `d455`, `oak-d`); the
    /// firmware is configured with its intrinsics.
    #[arg(long, default_value_t = hestia_sim::profile::CameraProfile::Paper)]
    pub camera: hestia_sim::profile::CameraProfile,
    /// Fail unless the final face coverage reaches this.
    #[arg(long, default_value_t = 0.0)]
    pub min_coverage: f32,
    /// Serve a ground station: the firmware waits idle for MAV_CMD_MISSION_START, model
    /// commands and MAVLink FTP, routed through the vehicle's ground-station port; runs
    /// until Ctrl-C, SIGTERM or the firmware's exit (`--timeout` does not apply).
    #[arg(long)]
    pub serve: bool,
    /// The ground-station UDP port on 127.0.0.1 with `--serve` (0: any free port).
    #[arg(long, default_value_t = 14551, requires = "serve")]
    pub gcs_port: u16,
    /// A MAVLink 2 signing key file (64 hex digits): the firmware is keyed with it and
    /// gets its own ground link (`mavlink.ground_endpoint`) on a free loopback port; with
    /// `--serve`, the printed `--connect` URL is that link (pass the same `--key` to
    /// `hestia flash`).
    #[arg(long, value_name = "FILE")]
    pub key: Option<PathBuf>,
}

/// A binary next to the running one.
pub fn sibling(name: &str, env: &str) -> Result<PathBuf> {
    if let Some(p) = std::env::var_os(env) {
        return Ok(PathBuf::from(p));
    }
    let exe = std::env::current_exe().context("locating this executable")?;
    let dir = exe.parent().context("executable has no folder")?;
    for d in [dir, dir.parent().unwrap_or(dir)] {
        let p = d.join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
        if p.is_file() {
            return Ok(p);
        }
    }
    bail!(
        "{name} not found next to {} (build it, or set {env})",
        exe.display()
    )
}

/// The planner to fly and its model. The shipped model flies by default; the firmware
/// itself falls back to `frontier` (logged) if the model it is given is refused.
fn choose_planner(a: &SitlArgs) -> Result<(String, Option<PathBuf>)> {
    let model = a
        .model
        .clone()
        .or_else(crate::planner_arg::default_model)
        .map(|m| std::path::absolute(&m).unwrap_or(m));
    let planner = match (&a.planner, &model) {
        (Some(p), _) => p.clone(),
        (None, Some(_)) => "policy".to_string(),
        (None, None) => "frontier".to_string(),
    };
    let model = model.filter(|_| planner == "policy");
    if planner == "policy" && model.is_none() {
        bail!(
            "--planner policy needs --model FILE ({} was not found)",
            crate::planner_arg::DEFAULT_MODEL
        );
    }
    Ok((planner, model))
}

/// The folder of the run: `--keep`'s (created), else a temporary one held in `tmp`.
fn run_dir(a: &SitlArgs, tmp: &mut Option<tempfile::TempDir>) -> Result<PathBuf> {
    match &a.keep {
        Some(d) => {
            std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
            Ok(d.clone())
        }
        None => Ok(tmp.insert(tempfile::tempdir()?).path().to_path_buf()),
    }
}

/// A string as JSON writes it (quoted), as the run's header has always shown the scene.
fn quoted(s: &str) -> String {
    serde_json::Value::from(s).to_string()
}

/// The ground truth at one view (from the vehicle's capture event).
#[derive(Debug, Clone, Copy, serde::Serialize)]
struct TruthAtView {
    view: usize,
    face_coverage: f64,
    voxel_coverage: f64,
}

/// How long the firmware gets to end its mission and print its result once the vehicle
/// crashed.
const CRASH_GRACE: Duration = Duration::from_secs(5);

/// Shows the mission's progress until the firmware exits (`None` on `--timeout`), keeping
/// each view's ground truth in `truth`. A crash ends it: the firmware is asked to stop.
fn follow(
    sitl: &mut Sitl,
    a: &SitlArgs,
    truth: &mut Vec<TruthAtView>,
) -> Result<Option<ExitStatus>> {
    let timeout = Duration::try_from_secs_f64(a.timeout.max(0.0)).unwrap_or(Duration::MAX);
    let start = Instant::now();
    loop {
        let status =
            sitl.wait_firmware(Duration::from_millis(250), |e| show_flight(e, a, truth))?;
        if status.is_some() {
            return Ok(status);
        }
        if sitl.crash().is_some() {
            println!("sitl: the vehicle crashed: stopping the firmware");
            return sitl.stop_firmware(CRASH_GRACE);
        }
        if start.elapsed() > timeout {
            println!("sitl: timed out after {:.0} s", a.timeout);
            return Ok(None);
        }
    }
}

/// Prints one vehicle event of a scripted run, keeping each view's ground truth.
fn show_flight(e: &VehicleEvent, a: &SitlArgs, truth: &mut Vec<TruthAtView>) {
    match e {
        VehicleEvent::Capture {
            view,
            face_coverage,
            voxel_coverage,
            ..
        } => {
            truth.push(TruthAtView {
                view: *view as usize,
                face_coverage: *face_coverage,
                voxel_coverage: *voxel_coverage,
            });
            println!(
                "view {view} of {}: face coverage {:.1}%, voxel coverage {:.1}%",
                a.views,
                face_coverage * 100.0,
                voxel_coverage * 100.0
            )
        }
        VehicleEvent::Status { text, .. } => println!("vehicle: {text}"),
        VehicleEvent::Crash(c) => println!("vehicle: CRASH: {c}"),
        _ => {}
    }
}

/// The ground-truth metrics of the vehicle's report.
fn print_metrics(r: &Report, wall: f64) {
    println!("--- sitl metrics ---");
    println!("views captured     {}", r.views_captured);
    println!(
        "face coverage      {:.1}%",
        f64::from(r.face_coverage) * 100.0
    );
    println!(
        "voxel coverage     {:.1}%",
        f64::from(r.voxel_coverage) * 100.0
    );
    println!("landed             {}", r.landed);
    println!(
        "setpoints          {} ({} outside the safe box)",
        r.setpoints, r.setpoint_violations
    );
    println!("fence breaches     {}", r.fence_breaches);
    match &r.crash {
        Some(c) => println!(
            "crashed            yes, at t = {:.1} s ({:.2} m body)",
            c.t_s, c.body_radius_m
        ),
        None => println!("crashed            no ({:.2} m body)", r.body_radius_m),
    }
    println!("corrupt frames     {}", r.camera.frames_corrupted);
    println!("distance flown     {:.1} m", f64::from(r.distance_m));
    println!(
        "simulated time     {:.1} s, wall time {:.1} s",
        r.sim_time_s, wall
    );
}

/// The firmware's own account.
fn print_firmware(fw: &FirmwareReport) {
    println!("firmware           {}", firmware_summary(fw));
}

/// The firmware's report in one line.
fn firmware_summary(fw: &FirmwareReport) -> String {
    format!(
        "{} ({}), fallbacks {}, corrupt camera input {}, onboard coverage {:.1}%",
        if fw.ok { "ok" } else { "failed" },
        fw.reason,
        fw.fallbacks,
        fw.malformed_camera,
        f64::from(fw.coverage_estimate) * 100.0
    )
}

/// Why the mission failed, if it did.
fn failures(
    status: Option<ExitStatus>,
    r: &Report,
    crash: Option<&Crash>,
    min_coverage: f32,
) -> Vec<String> {
    let mut failures = Vec::new();
    if let Some(c) = crash {
        failures.push(format!("the vehicle {c}"));
    }
    match status {
        Some(s) if s.success() => {}
        Some(s) => failures.push(format!(
            "hestia-firmware exited with {s} (see firmware.log)"
        )),
        None => failures.push("timed out".into()),
    }
    if !r.landed {
        failures.push("the vehicle did not land".into());
    }
    if r.setpoint_violations != 0 {
        failures.push("setpoints outside the safe box".into());
    }
    if r.face_coverage < min_coverage {
        failures.push(format!(
            "face coverage {:.3} below {}",
            f64::from(r.face_coverage),
            min_coverage
        ));
    }
    failures
}

/// Serving: prints each mission's result as the firmware prints it, and the vehicle's
/// progress, until a signal (`None`) or the firmware's exit (its status).
fn serve(sitl: &mut Sitl, a: &SitlArgs) -> Result<Option<ExitStatus>> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&stop))
            .context("installing signal handlers")?;
    }
    let mut shown = 0;
    loop {
        let status = sitl.wait_firmware(Duration::from_millis(250), |e| match e {
            VehicleEvent::Capture {
                view,
                face_coverage,
                ..
            } => println!(
                "view {view} of {}: face coverage {:.1}%",
                a.views,
                face_coverage * 100.0
            ),
            VehicleEvent::Status { text, .. } => println!("vehicle: {text}"),
            VehicleEvent::Crash(c) => println!("vehicle: CRASH: {c}"),
            VehicleEvent::Armed { .. } => println!("vehicle: armed"),
            VehicleEvent::Disarmed { landed, .. } => {
                println!(
                    "vehicle: disarmed ({})",
                    if *landed { "landed" } else { "in the air" }
                )
            }
            _ => {}
        })?;
        show_results(sitl, &mut shown);
        if let Some(s) = status {
            println!("sitl: the firmware exited ({s})");
            return Ok(status);
        }
        if stop.load(Ordering::SeqCst) {
            println!("sitl: stopping");
            // Asked to stop: how the firmware ended a mission in flight is in its result.
            sitl.stop_firmware(REPORT_GRACE)?;
            show_results(sitl, &mut shown);
            return Ok(None);
        }
    }
}

/// Prints the missions' results past the first `shown`, from the firmware's log.
fn show_results(sitl: &Sitl, shown: &mut usize) {
    let results = sitl.firmware_results();
    for (i, fw) in results.iter().enumerate().skip(*shown) {
        println!(
            "mission {}: {} views, {}",
            i + 1,
            fw.views_taken,
            firmware_summary(fw)
        );
    }
    *shown = (*shown).max(results.len());
}

/// Copies the run's recordings into `out`, each with the ground truth beside it.
fn keep_recordings(dir: &Path, out: &Path, truth: &[TruthAtView], report: &Report) -> Result<()> {
    let from = dir.join("state").join("recordings");
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut kept = 0;
    for entry in std::fs::read_dir(&from).with_context(|| format!("reading {}", from.display()))? {
        let path = entry?.path();
        let Some(name) = path.file_name() else {
            continue;
        };
        if path.extension().is_none_or(|e| e != "mcap") {
            continue;
        }
        let to = out.join(name);
        std::fs::copy(&path, &to).with_context(|| format!("copying {}", path.display()))?;
        // The companion's end-of-mission cloud (`recorder.cloud`), when it wrote one.
        let cloud = path.with_extension("cloud.ply");
        if cloud.is_file() {
            let dest = to.with_extension("cloud.ply");
            std::fs::copy(&cloud, &dest).with_context(|| format!("copying {}", cloud.display()))?;
            println!("sitl: the companion's cloud {}", dest.display());
        }
        let json = serde_json::json!({ "views": truth, "report": report });
        std::fs::write(
            hestia_host::replay::png::truth_path(&to),
            serde_json::to_string_pretty(&json)?,
        )?;
        println!(
            "sitl: recording {} (replay: hestia replay {})",
            to.display(),
            to.display()
        );
        kept += 1;
    }
    if kept == 0 {
        bail!("the firmware left no recording in {}", from.display());
    }
    Ok(())
}

/// Runs a SITL mission (or serves, with `--serve`); `Ok(false)` when the mission failed.
pub fn run(a: &SitlArgs) -> Result<bool> {
    let vehicle_bin = sibling("hestia-vehicle", "HESTIA_VEHICLE")?;
    let firmware_bin = sibling("hestia-firmware", "HESTIA_FIRMWARE")?;
    let (planner, model) = choose_planner(a)?;
    let mut tmp = None;
    let dir = run_dir(a, &mut tmp)?;
    let mut sitl = Sitl::launch(&SitlOptions {
        vehicle_bin,
        firmware_bin,
        dir: dir.clone(),
        scene: a.scene.clone(),
        autopilot: a.autopilot,
        speedup: a.speedup,
        vehicle_args: a.vehicle_arg.clone(),
        // The SITL firmware config keeps `safety.vehicle_radius_m`'s default, the same
        // constant (`--vehicle-arg=--body-radius=M` tries another body).
        body_radius_m: DEFAULT_BODY_RADIUS_M,
        planner: planner.clone(),
        model,
        views: a.views,
        firmware_toml: a.firmware_toml.clone(),
        camera: a.camera,
        serve: a.serve.then_some(a.gcs_port),
        key: a.key.clone(),
    })?;
    println!(
        "sitl: {}{} ({}), planner {}, {} views{}, speedup {}; logs in {}",
        if a.serve { "serving " } else { "" },
        quoted(sitl.scene()),
        a.autopilot,
        planner,
        a.views,
        if a.serve { " a mission" } else { "" },
        a.speedup,
        dir.display()
    );
    if a.serve {
        let url = sitl
            .connect()
            .context("the vehicle gave no ground-station port")?;
        println!("sitl: ground station: --connect {url}");
        println!("sitl: e.g. hestia flash models/hestia-default.onnx --connect {url}");
        let status = serve(&mut sitl, a)?;
        let finished = sitl.finish(REPORT_GRACE)?;
        print_metrics(&finished.vehicle, finished.vehicle.wall_time_s);
        drop(sitl);
        if let Some(c) = &finished.crash {
            println!("FAILED: the vehicle {c}");
        }
        // Stopped by a signal (the firmware then ends cleanly) or a clean exit, no crash.
        return Ok(status.is_none_or(|s| s.success()) && finished.crash.is_none());
    }
    let start = Instant::now();
    let mut truth = Vec::new();
    let status = follow(&mut sitl, a, &mut truth)?;
    let finished = sitl.finish(REPORT_GRACE)?;
    if let Some(out) = &a.record {
        keep_recordings(&dir, out, &truth, &finished.vehicle)?;
    }
    if let Some(out) = &a.reconstruct {
        hestia_host::reconstruct::run(&hestia_host::reconstruct::ReconstructArgs::defaults(
            dir.join("state").join("recordings"),
            out.clone(),
        ))?;
    }
    print_metrics(&finished.vehicle, start.elapsed().as_secs_f64());
    if let Some(fw) = &finished.firmware {
        print_firmware(fw);
    }
    let failures = failures(
        status,
        &finished.vehicle,
        finished.crash.as_ref(),
        a.min_coverage,
    );
    for f in &failures {
        println!("FAILED: {f}");
    }
    if failures.is_empty() {
        println!("mission completed");
    }
    drop(sitl);
    Ok(failures.is_empty())
}
